# craft4 as the paper's §6 describes it: r from eq. 5's own formula, r^2 = (1/m) sum |b_i|^2, on
# the paper's 0.28 m x 0.28 m anchor square (anchors at (+-0.14, +-0.14, 0)): r = 0.14 sqrt(2)
# = 0.198 m. (Our craft4 anchors sit 0.10 m above P, which would give 0.222 m.) Mass: Table 1's
# 7.515 kg (the text says 5.6 kg). experiment=paper (the default of scripts/track.py) selects it.
defaults:
  - craft4
  - _self_

name: craft4_paper
characteristic_length: 0.19798989873223332
