# The reference corridor with an undeclared density_relaxation effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-density-relaxation
effects: [density_relaxation]
truth: {alpha: 2.0, c: 1.5, eta: 1.0}
