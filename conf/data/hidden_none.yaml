# The reference corridor with no effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-none
truth: {alpha: 2.0, c: 1.5}
