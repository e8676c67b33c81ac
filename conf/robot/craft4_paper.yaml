# craft4 with the paper's characteristic length (Table 1: r = 0.396 m, which is r^2 = sum |b_i|^2
# for anchors at (±0.14, ±0.14, 0)) in place of eq. 5's default r^2 = (1/m) sum |b_i|^2.
# experiment=paper (the default of scripts/track.py) selects it.
defaults:
  - craft4
  - _self_

name: craft4_paper
characteristic_length: 0.396
