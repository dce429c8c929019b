# crowd-pinn-diagnose: crowd-pinn-train's config plus the diagnosis group (conf/diagnosis/).
defaults:
  - train
  - diagnosis: default
  - _self_
