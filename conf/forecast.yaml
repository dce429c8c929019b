# crowd-pinn-forecast: calibrate models by simulation on the first part of a measured run and
# forecast the held-out last part from its measured start state and boundary data, beside the
# baselines (persistence, per-cell mean, Weidmann's LWR). Writes forecast.json, forecast.md and
# figures to the run directory and one MLflow run.
#   crowd-pinn-forecast data=hermes_corridor data.run=uo-180-180-095.txt
#   crowd-pinn-forecast data=hermes_corridor data.run=uo-050-180-180.txt data.runs=[uo-060-180-180.txt,uo-070-180-180.txt]
#     (calibrated on data.runs together, with shared parameters; forecasts data.run, which the fit never saw)
defaults:
  - data: hermes_corridor
  - forecast_settings: default   # forecast.* (conf/forecast_settings/default.yaml)
  - tracking: sqlite
  - paths: default
  - hydra: default
  - _self_

debug: false

