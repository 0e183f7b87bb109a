description: >-
  Table 1 at a length where the forward agents park, on a CPU: SAC, DSAC and DREDQ standalone at
  the `small` profile's sizes, 3 seeds (IQM of 3 is their mean) × 150 000 steps, the update
  captured as one graph (compile: true, ~2x the eager updates/s on a CPU; the same update to
  float rounding). Measured curves (seed 0, this plan's settings): SAC 4.9 at 35 k steps and
  9.9 at 150 k; DREDQ 5.6 at 30 k. WCSAC is left out: its update is not captured, and at eager
  speed it alone would take longer than the three others. About 2 h on 2 cores, 2 runs at once
  (seed 0 with two runs at once: SAC ~205 steps/s, DSAC ~110).
paper: table1
seeds: [0, 1, 2]
steps: 150000
runs:
  sac: {agent: sac, profile: small, set: &cadence {compile: true, eval_every: 10000, checkpoint_every: 10000}}
  # cost: wall time relative to SAC's (2026-12-23's runs, two at once: 13-16, 22-27, 39-44 min),
  # so that each seed starts DREDQ first and the plan does not end on a DREDQ run alone.
  dsac: {agent: dsac, profile: small, set: *cadence, cost: 1.8}
  dredq: {agent: dredq, profile: small, set: *cadence, cost: 2.9}
