description: >-
  Tables 2-3 at a length where the forward agents park, on a CPU: the five pairings at the `small`
  profile's network sizes with SPEC §3's phases (300 forward and 300 reset steps, early aborts
  after 5 000 reset steps) and SPEC §2's warm-up (5 000 steps) and batch (128) — set here, because
  `--profile small` in SRRL runs otherwise shortens them to the demo's 100/50-step phases, in which
  no forward agent can park and most reset phases time out. 3 seeds (IQM of 3 is their mean) ×
  150 000 steps, every learner's update captured as one graph (compile: true). 150 k steps is 1/10
  of the paper's 1.5·10^6: the forward agents park by then (Table 1's CPU curves), so the hard
  resets counted are those of agents that reach the bay. Measured whole on a 2-core AMD EPYC VM, 2
  runs at once, DREDQ + EBSAC first: 109 min (2026-12-24, with that day's critic layers;
  SAC-forward runs 11-14 min, DREDQ + EBSAC 23-25). Before them ~2.2 h (2026-12-23) to 2.8 h
  (2026-12-21) on other VMs, simulated from their measured runs. With the matmul route (oneDNN,
  eaab7af) on the day's fifth VM, an AVX-512 EPYC: 51.5 min (runs 4.5-10 min, DREDQ + EBSAC
  8-12; docs/results/tables23-cpu-2026-12-24-fifth.md).
paper: tables23
seeds: [0, 1, 2]
steps: 150000
runs:
  sac-external:
    framework: external
    forward: sac
    profile: small
    set: &cadence
      forward_step_limit: 300
      reset_step_limit: 300
      abort_min_reset_steps: 5000
      forward.warmup_steps: 5000
      reset.warmup_steps: 5000
      forward.batch_size: 128
      reset.batch_size: 128
      forward.compile: true
      reset.compile: true
      eval_every: 10000
      checkpoint_every: 10000
  lnt-sparse:
    {framework: srrl, forward: sac, reset: lnt, profile: small, set: {<<: *cadence, reset_reward: sparse}}
  lnt-dense:
    {framework: srrl, forward: sac, reset: lnt, profile: small, set: {<<: *cadence, reset_reward: dense}}
  sac-ebsac: {framework: srrl, forward: sac, reset: ebsac, profile: small, set: *cadence}
  # cost: wall time relative to the others (2026-12-23's seeds 1-2: 27-29 min against 12-15), so
  # that each seed starts it first and the plan does not end on it alone (98 -> ~87 min for them).
  dredq-ebsac: {framework: srrl, forward: dredq, reset: ebsac, profile: small, set: *cadence, cost: 2}
