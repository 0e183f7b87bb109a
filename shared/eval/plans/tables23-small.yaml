description: >-
  Tables 2-3 in the small: the five pairings at the `small` profile's sizes with the paper's
  phase lengths (300 forward and 300 reset steps, so LNT's abort score of 15 holds), shorter
  warm-ups, 3 seeds (IQM of 3 is their mean) × 12 000 steps: 15 runs, about an hour on 2 free
  cores (10 runs took 55 min on 2 cores shared with other work). Far too short to learn the task
  (the paper: 1.5·10^6 steps); it shows the hard-reset bookkeeping and the early ordering.
paper: tables23
seeds: [0, 1, 2]
steps: 12000
runs:
  sac-external:
    framework: external
    forward: sac
    profile: small
    set: &phases
      forward_step_limit: 300
      reset_step_limit: 300
      abort_min_reset_steps: 1000
      forward.warmup_steps: 1000
      reset.warmup_steps: 500
      eval_every: 2000
      checkpoint_every: 2000
  lnt-sparse:
    {framework: srrl, forward: sac, reset: lnt, profile: small, set: {<<: *phases, reset_reward: sparse}}
  lnt-dense:
    {framework: srrl, forward: sac, reset: lnt, profile: small, set: {<<: *phases, reset_reward: dense}}
  sac-ebsac: {framework: srrl, forward: sac, reset: ebsac, profile: small, set: *phases}
  dredq-ebsac: {framework: srrl, forward: dredq, reset: ebsac, profile: small, set: *phases}
