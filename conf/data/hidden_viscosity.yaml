# The reference corridor with an undeclared viscosity effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-viscosity
effects: [viscosity]
truth: {alpha: 2.0, c: 1.5, mu: 0.5}
