description: >-
  Paper Table 1 and Fig. 3: the standalone agents with classic resets on the charging bay,
  10^6 steps, 10 seeds, the paper's sizes. WCSAC's cost is the collision flag (cost_margin 0.0,
  the public cfg/wcsac.yaml); the SRRL runs keep the 0.3 m buffer.
paper: table1
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
steps: 1000000
runs:
  sac: {agent: sac}
  redq: {agent: redq}
  wcsac: {agent: wcsac, env_set: {cost_margin: 0.0}}
  dsac: {agent: dsac}
  dredq: {agent: dredq}
