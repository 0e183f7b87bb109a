"""Transport: every message and its codec (messages.py, codec.py; pure), every key expression
(keys.py), the Zenoh session (bus.py with bus_session.py and bus_queries.py: the only modules
that import zenoh) and TLS (tls.py)."""
