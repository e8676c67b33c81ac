# Top-level config of scripts/track.py (grown by the tracking issue).
defaults:
  - robot: craft4
  - _self_
