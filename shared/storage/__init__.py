"""Storage: the one checkpoint format (checkpoint.py: atomic, fsynced, no pickle; packed.py, its
msgpack container for states without tensors), every path of a run folder (run_folder.py),
metrics.jsonl and TensorBoard (metrics.py), the supervisor's outbox (outbox.py) and the run's
integrity check (integrity.py), the operators' audit log (audit.py). Depends on nothing of ours."""
