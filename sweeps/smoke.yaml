# A tiny grid that runs in seconds: checks that a sweep runs end to end,
# on a local Dask cluster or on the one given by --scheduler.
name: smoke
description: Both HUCB readings x two seeds on the paper's maze, 10 environments each.
base:
  evaluate:
    envs: 10
    autonomy_starts: 20
grid:
  hucb.score: [signed, absolute]
  layout: [default]
  seed: [0, 1]
