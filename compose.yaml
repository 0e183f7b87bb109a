# Deployment of the SRRL services (SPEC §4): one Zenoh router and one container per process.
#
#   robot host (router, sim or the robot's driver, actors, supervisor):
#     SRRL_OPERATOR_TOKEN=... docker compose up -d
#   everything on one machine (CPU, or a GPU with the CUDA image):
#     docker compose --profile learner up -d
#   learners on a separate GPU host, connected to the robot host's router:
#     SRRL_ZENOH=tcp/<robot-host>:7447 docker compose -f compose.yaml -f compose.gpu.yaml \
#       --profile learner up -d
#
# Variables (all optional here): SRRL_ROBOT (r0), SRRL_ZENOH (the router, tcp/zenoh:7447),
# SRRL_PACING (realtime | lockstep), SRRL_PROFILE (paper | small), SRRL_SEED (0), SRRL_MAX_STEPS,
# SRRL_RUN (the supervisor's run folder in the `runs` volume; must be new), SRRL_HTTP_PORT (8080),
# SRRL_OPERATOR_TOKEN (the operator's ack token), SRRL_DEVICE (learners: auto | cpu | cuda),
# SRRL_AUTO_ACK (1: simulation, the supervisor acknowledges hard resets itself), SRRL_TAG (image tag),
# SRRL_MATMUL (auto | mkl | onednn: which library does the fp32 CPU matmuls, shared/rl/perf.py).
#
# Every process is a Zenoh *client* of the router: a router does not relay between peers. The run
# configuration flags (--profile, --seed, --pacing, ...) must be the same in every command: each
# process reports a digest of its configuration in its heartbeat. YAML cannot concatenate lists, so
# the common flags are repeated in each command; keep them in step.

x-srrl: &srrl
  image: srrl:${SRRL_TAG:-latest}
  build:
    context: .
  init: true  # PID 1 that forwards SIGTERM and reaps; the services exit within a second of it
  restart: unless-stopped
  stop_grace_period: 5s
  environment:
    SRRL_MATMUL: ${SRRL_MATMUL:-auto}  # the same in every process of a run
  volumes:
    - runs:/app/runs
  logging:
    driver: json-file
    options:
      max-size: "20m"
      max-file: "5"

# The robot side starts after the router. The router has no healthcheck, so `service_started`:
# zenohd has no probe command, what the eclipse/zenoh image carries besides zenohd (curl, wget, nc)
# is not documented, and its only HTTP endpoint, the REST plugin (--rest-http-port), would answer
# GET *and PUT* on every key without authentication (a PUT on srrl/<robot>/cmd moves the robot).
# A client that starts before the router listens exits and is restarted (`unless-stopped`).
x-robot-side: &robot-side
  <<: *srrl
  depends_on:
    zenoh:
      condition: service_started

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    ports:
      - "7447:7447"
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    # A Python router serves as well: `srrl router --listen tcp/0.0.0.0:7447` in the srrl image.

  # The simulator; on a real robot this container is replaced by the robot's driver
  # (docs/robot-driver.md). It stops the platform when no command came for 2 control periods.
  sim:
    <<: *robot-side
    command: [
      "srrl-sim", "--deadline-periods", "2", "--out", "/app/runs/${SRRL_RUN:-run}",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

  actor-forward:
    <<: *robot-side
    command: [
      "srrl-actor", "--role", "forward",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

  actor-reset:
    <<: *robot-side
    command: [
      "srrl-actor", "--role", "reset",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

  # The state machine and the operator's page. No --auto-ack: a hard reset waits for a person.
  # Not restarted after a crash mid-run: --out must be a new folder, and a new supervisor would
  # number its commands from 1 again, which the robot takes for resends. A few retries cover a
  # start before the router listens. SRRL_RUN names the run's folder in the `runs` volume.
  supervisor:
    <<: *robot-side
    restart: on-failure:3
    command: [
      "srrl-supervisor", "--max-steps", "${SRRL_MAX_STEPS:-1500000}",
      "--out", "/app/runs/${SRRL_RUN:-run}",
      "--http-host", "0.0.0.0", "--http-port", "${SRRL_HTTP_PORT:-8080}",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]
    environment:
      SRRL_OPERATOR_TOKEN: ${SRRL_OPERATOR_TOKEN:-}
      SRRL_AUTO_ACK: ${SRRL_AUTO_ACK:-}  # 1: simulation, hard resets acknowledged at once
    ports:
      - "${SRRL_HTTP_PORT:-8080}:${SRRL_HTTP_PORT:-8080}"
    healthcheck:  # /health answers 503 until every service is alive
      test: [
        "CMD", "python", "-c",
        "import urllib.request as u; u.urlopen('http://127.0.0.1:${SRRL_HTTP_PORT:-8080}/health', timeout=3)",
      ]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s

  # The learners, on the GPU host in production (compose.gpu.yaml). No depends_on: there the router
  # is on another machine; a learner that starts first is restarted until the router answers.
  learner-forward:
    <<: *srrl
    profiles: ["learner"]
    command: [
      "srrl-learner", "--role", "forward", "--device", "${SRRL_DEVICE:-auto}",
      "--out", "/app/runs/${SRRL_RUN:-run}",
      "--checkpoint-dir", "/app/runs/${SRRL_RUN:-run}/checkpoints",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

  learner-reset:
    <<: *srrl
    profiles: ["learner"]
    command: [
      "srrl-learner", "--role", "reset", "--device", "${SRRL_DEVICE:-auto}",
      "--out", "/app/runs/${SRRL_RUN:-run}",
      "--checkpoint-dir", "/app/runs/${SRRL_RUN:-run}/checkpoints",
      "--robot", "${SRRL_ROBOT:-r0}",
      "--mode", "client", "--connect", "${SRRL_ZENOH:-tcp/zenoh:7447}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

volumes:
  runs:  # supervisor output and learner checkpoints
