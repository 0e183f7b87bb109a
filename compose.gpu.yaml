# The GPU host: the two learners, each with the GPU, clients of the router on the robot host.
#
#   SRRL_ZENOH=tcp/<robot-host>:7447 TORCH_INDEX_URL=<PyTorch's CUDA wheel index for 2.13.0> \
#     docker compose -f compose.yaml -f compose.gpu.yaml --profile learner up -d --build
#
# Needs the NVIDIA Container Toolkit. SRRL_ZENOH is required here: the default router
# (tcp/zenoh:7447) is on the robot host, not on this one. The robot-side services are moved to the
# profile `robot`, so this host never starts a second router, simulator or supervisor (a second
# supervisor or sim on the same bus would command, or answer for, the same robot).
# Use the same SRRL_ROBOT, SRRL_PACING, SRRL_PROFILE and SRRL_SEED as on the robot host.

x-gpu: &gpu
  image: srrl:gpu
  build:
    context: .
    args:
      TORCH_INDEX_URL: ${TORCH_INDEX_URL:-}  # empty: the default torch; give the CUDA index
  deploy:
    resources:
      reservations:
        devices:
          - driver: nvidia
            count: 1  # both learners get the host's first GPU (the agents are small)
            capabilities: [gpu]

x-robot-only: &robot-only
  profiles: ["robot"]

services:
  zenoh: *robot-only
  sim: *robot-only
  actor-forward: *robot-only
  actor-reset: *robot-only
  supervisor: *robot-only

  # --device cuda, not auto: a learner that finds no GPU fails instead of training on the CPU.
  learner-forward:
    <<: *gpu
    command: [
      "srrl-learner", "--role", "forward", "--device", "${SRRL_DEVICE:-cuda}",
      "--out", "/app/runs/${SRRL_RUN:-run}",
      "--checkpoint-dir", "/app/runs/${SRRL_RUN:-run}/checkpoints",
      "--robot", "${SRRL_ROBOT:-r0}", "--mode", "client",
      "--connect", "${SRRL_ZENOH:?set SRRL_ZENOH to the robot host's router (tcp/HOST:7447)}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]

  learner-reset:
    <<: *gpu
    command: [
      "srrl-learner", "--role", "reset", "--device", "${SRRL_DEVICE:-cuda}",
      "--out", "/app/runs/${SRRL_RUN:-run}",
      "--checkpoint-dir", "/app/runs/${SRRL_RUN:-run}/checkpoints",
      "--robot", "${SRRL_ROBOT:-r0}", "--mode", "client",
      "--connect", "${SRRL_ZENOH:?set SRRL_ZENOH to the robot host's router (tcp/HOST:7447)}",
      "--pacing", "${SRRL_PACING:-realtime}", "--profile", "${SRRL_PROFILE:-paper}",
      "--seed", "${SRRL_SEED:-0}",
    ]
