# The reference corridor with an undeclared anticipation effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-anticipation
effects: [anticipation]
truth: {alpha: 2.0, c: 1.5, ell: 1.0}
