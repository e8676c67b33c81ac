# @package _global_
# experiment=paper with Table 1's printed r = 0.396 m instead of eq. 5's 0.198 m: the other reading
# of the paper (the threshold admits length errors proportional to r).
#   python scripts/track.py experiment=paper_table1_r
defaults:
  - paper
  - override /robot: craft4_table1
