"""The in-process wiring: the standalone trainer (one agent, classic resets; standalone.py) and
the SRRL trainer (srrl.py: the loop's in-process Backend; srrl_run.py: its run folder)."""
