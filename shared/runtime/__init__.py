"""Runtime: the skeleton every service process runs in (service.py; its flags: flags.py; its
housekeeping: process.py), the sim's latencies (latency.py), small network helpers (net.py)."""
