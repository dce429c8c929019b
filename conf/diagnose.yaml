# crowd-pinn-diagnose: crowd-pinn-train's config plus the diagnosis group (conf/diagnosis/), and the
# forecast's settings (conf/forecast_settings/) for the loop's simulation fitter on measured fields.
defaults:
  - train
  - diagnosis: default
  - forecast_settings: default
  - _self_
