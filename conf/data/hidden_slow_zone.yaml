# The reference corridor where people slow down in a zone (v0 scaled by 0.5 in x 12-16 m, y 3-7 m):
# an effect in no library entry (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-slow-zone
slow_zones:
  - {box: [[12.0, 16.0], [3.0, 7.0]], factor: 0.5, edge: 0.5}
