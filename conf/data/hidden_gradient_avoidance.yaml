# The reference corridor with an undeclared gradient_avoidance effect in the data-generating model
# (the diagnosis study, docs/diagnosis.md).
defaults:
  - synthetic
  - _self_
name: corridor-gradient-avoidance
effects: [gradient_avoidance]
truth: {alpha: 2.0, c: 1.5, beta: 1.0}
