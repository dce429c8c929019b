# The diagnosis as it ran before the score test: forward stepwise selection by fixed floor multiples, one null twin
# warm-started from the base fit (100 iterations), no detection limits. docs/diagnosis.md's tables of today's
# results used it:  crowd-pinn-diagnose diagnosis=stepwise
defaults:
  - default
  - override selector: stepwise
  - _self_
name: stepwise
twins: 1
detection: null
fit:
  twin: 100
twin:
  initial: fitted       # as it ran then: the twin from the base fit's state at t0
  warm_start: true
