"""`GET /metrics` in Prometheus text format (prometheus-client): read from the status board and
the operator at scrape time, plus the control-loop latency histogram the loop fills in."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from shared.transport.keys import service_name

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
CAUSES = ("forward_violation", "reset_violation", "reset_timeout", "episode_end")


class _StatusCollector(Collector):
    def __init__(self, status: Any):
        self._status = status  # () -> the /api/status dict

    def collect(self) -> Iterator[Any]:
        s = self._status()
        robot = s["robot"]
        steps = CounterMetricFamily("srrl_steps", "executed robot steps", labels=["robot"])
        steps.add_metric([robot], s.get("steps", 0))
        yield steps
        hard = CounterMetricFamily(
            "srrl_hard_resets", "hard resets by cause", labels=["robot", "cause"]
        )
        by_cause = s.get("hard_resets_by_cause") or {}
        for cause in CAUSES:
            hard.add_metric([robot, cause], by_cause.get(cause, 0))
        yield hard
        pending = GaugeMetricFamily(
            "srrl_pending_hard_resets", "hard resets waiting for a human", labels=["robot"]
        )
        pending.add_metric([robot], len(s.get("pending_hard_resets") or []))
        yield pending
        held = CounterMetricFamily(
            "srrl_held_seconds", "time held waiting for a human", labels=["robot"]
        )
        held.add_metric([robot], float(s.get("held_s") or 0.0))
        yield held
        stopped = GaugeMetricFamily(
            "srrl_stopped", "1 while the Stop button holds the robot", labels=["robot"]
        )
        stopped.add_metric([robot], 0.0 if s.get("stopped") is None else 1.0)
        yield stopped
        updates = CounterMetricFamily("srrl_learner_updates", "gradient updates", labels=["role"])
        version = GaugeMetricFamily(
            "srrl_weights_version", "weights version", labels=["service", "role"]
        )
        for role, ls in (s.get("learner") or {}).items():
            updates.add_metric([role], ls.get("updates", 0))
            version.add_metric(["learner", role], ls.get("weights_version", 0))
        for role, act in (s.get("actors") or {}).items():
            version.add_metric(["actor", role], act.get("weights_version", 0))
        yield updates
        yield version
        dropped = CounterMetricFamily(
            "srrl_dropped_messages", "messages dropped by a decoder", labels=["source"]
        )
        for source, n in ((s.get("dropped_messages") or {}).get("by_source") or {}).items():
            dropped.add_metric([source], n)
        yield dropped
        refused = CounterMetricFamily(
            "srrl_refused_requests", "HTTP requests refused (4xx), by code", labels=["code"]
        )
        for code, n in ((s.get("refused_requests") or {}).get("by_code") or {}).items():
            refused.add_metric([code], n)
        yield refused
        failures = CounterMetricFamily(
            "srrl_checkpoint_failures", "checkpoint writes that failed", labels=["service"]
        )
        failures.add_metric(["supervisor"], s.get("checkpoint_failures") or 0)
        for role, ls in (s.get("learner") or {}).items():
            failures.add_metric([service_name("learner", role)], ls.get("checkpoint_failures", 0))
        yield failures
        alive = GaugeMetricFamily(
            "srrl_service_alive", "1 while a service is alive", labels=["service"]
        )
        restarts = CounterMetricFamily(
            "srrl_service_restarts",
            "times a service came back as a new process",
            labels=["service"],
        )
        for name, svc in (s.get("services") or {}).items():
            alive.add_metric([name], 1.0 if svc.get("alive") else 0.0)
            restarts.add_metric([name], svc.get("restarts", 0))
        yield alive
        yield restarts


class Metrics:
    def __init__(self, status: Any):
        self.registry = CollectorRegistry()
        self.registry.register(_StatusCollector(status))
        self.latency = Histogram(
            "srrl_control_latency_seconds",
            "observation received → next command sent, at the supervisor",
            buckets=(0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5, 1.0, 5.0),
            registry=self.registry,
        )

    def render(self) -> bytes:
        return generate_latest(self.registry)
