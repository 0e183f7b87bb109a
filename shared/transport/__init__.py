"""Transport: every message and its codec (messages.py, codec.py; pure), every key expression
(keys.py), the Zenoh session (bus.py: the only module that imports zenoh) and TLS (tls.py)."""
