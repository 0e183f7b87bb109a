description: >-
  Table 1 in the small: the same five standalone agents at the `small` profile's sizes, 3 seeds
  (IQM of 3 is their mean; enough to see an ordering, not to bound it tightly) × 10 000 steps, so
  that all 15 runs finish on a 2-core CPU in about an hour. WCSAC's cost is the collision flag
  (cost_margin 0.0), as in the paper's Table 1.
paper: table1
seeds: [0, 1, 2]
steps: 10000
runs:
  sac: {agent: sac, profile: small, set: &cadence {warmup_steps: 1000, eval_every: 2000, checkpoint_every: 2000}}
  redq: {agent: redq, profile: small, set: *cadence}
  wcsac: {agent: wcsac, profile: small, set: *cadence, env_set: {cost_margin: 0.0}}
  dsac: {agent: dsac, profile: small, set: *cadence}
  dredq: {agent: dredq, profile: small, set: *cadence}
