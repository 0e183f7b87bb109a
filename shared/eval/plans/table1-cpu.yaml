description: >-
  Table 1 at a length where the forward agents park, on a CPU: SAC, DSAC, DREDQ and WCSAC
  standalone at the `small` profile's sizes, 3 seeds (IQM of 3 is their mean) × 150 000 steps.
  Every agent captures its update as one graph (compile: true, ~2x the eager updates/s on a CPU;
  the same update to float rounding); WCSAC with cost_margin 0 (cost = collision, the public
  cfg/wcsac.yaml). Measured whole on 2026-12-24's third 2-core EPYC, two runs at once
  (docs/results/table1-cpu-2026-12-24-whole.md): 74 min for the 12 runs; a run takes SAC 6-7
  min, DSAC 11-13, WCSAC 11-14, DREDQ 17-20. Curves (seed 0): SAC 4.5 at 40 k, 9.9 at 150 k;
  DREDQ 5.8 at 40 k. With the matmul route (oneDNN, 8656423) on AVX-512 EPYCs: 71.5 min in two
  pieces (docs/results/table1-cpu-2026-12-24-onednn.md).
paper: table1
seeds: [0, 1, 2]
steps: 150000
runs:
  sac: {agent: sac, profile: small, set: &cadence {compile: true, eval_every: 10000, checkpoint_every: 10000}}
  # cost: wall time relative to SAC's (2026-12-24's whole run, two at once: SAC 6-7 min, DSAC
  # 11-13, WCSAC 11-14, DREDQ 17-20), so that each seed starts its longest runs first and the
  # plan does not end on one of them alone.
  dsac: {agent: dsac, profile: small, set: *cadence, cost: 1.8}
  dredq: {agent: dredq, profile: small, set: *cadence, cost: 2.8}
  wcsac:
    agent: wcsac
    profile: small
    set: *cadence
    env_set: {cost_margin: 0.0}
    cost: 1.9
