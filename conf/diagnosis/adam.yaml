# The diagnosis as it ran before natgrad fitted every effect: Adam, 15,000 iterations a fit (the
# optimizer's and trainer's own budget), the twin fitted from a fresh network, the stepwise selector with one
# twin and no detection limits. docs/diagnosis.md's first study used it:  crowd-pinn-diagnose diagnosis=adam
defaults:
  - default
  - override selector: stepwise
  - override /optimizer@_global_.optimizer: adam
  - _self_
name: adam
fit: null
bias_correction: false  # as the earlier configuration ran (its bias twin would be 15,000 Adam steps)
twins: 1
detection: null
twin:
  initial: fitted       # as it ran then: the twin from the base fit's state at t0
  warm_start: false
