# craft4 with the characteristic length printed in the paper's Table 1, r = 0.396 m: that is
# r^2 = sum |b_i|^2 over the 0.28 m x 0.28 m anchor square (a sum where eq. 5 takes the mean).
# experiment=paper_table1_r selects it.
defaults:
  - craft4
  - _self_

name: craft4_table1
characteristic_length: 0.396
