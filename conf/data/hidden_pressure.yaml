# The reference corridor with an undeclared pressure effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-pressure
effects: [pressure]
truth: {alpha: 2.0, c: 1.5, kappa: 0.3}
