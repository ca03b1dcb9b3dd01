# Which metric wins under which reading of the paper? The HUCB score as the
# paper writes it (absolute, |Q - UCB|) or signed (UCB - Q); random or fixed
# training starts; the calibrated learning rate 0.0085 or 0.5, with the
# default exploration 0.1 or 0.7 (alpha 0.5 with epsilon 0.7 brings fixed
# starts near the paper's accuracy). Three seeds each, on the paper's maze
# with its budget (200 environments x 9,000 episodes): 16 regimes, 48 cells.
name: fidelity
description: HUCB readings x training start modes x learning rates (x exploration), three seeds, the paper's maze and budget.
grid:
  hucb.score: [signed, absolute]
  train.start: [random, fixed]
  train.alpha: [0.0085, 0.5]
  train.epsilon: [0.1, 0.7]
  layout: [default]
  seed: [0, 1, 2]
