# Which metric wins under which reading of the paper: the HUCB score as the
# paper writes it (absolute, |Q - UCB|) or signed (UCB - Q), random or fixed
# training starts, and three learning rates (the calibrated default 0.0085,
# 0.05, and 0.5, the rate that brings fixed starts near the paper's accuracy
# with epsilon 0.7), over three seeds, on the paper's maze with its budget
# (200 environments x 9,000 episodes each): 36 cells.
name: fidelity
description: HUCB readings x training start modes x learning rates, three seeds, the paper's maze and budget.
grid:
  hucb.score: [signed, absolute]
  train.start: [random, fixed]
  train.alpha: [0.0085, 0.05, 0.5]
  layout: [default]
  seed: [0, 1, 2]
