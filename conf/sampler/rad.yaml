# residual-based adaptive distribution (RAD, Wu et al. 2023): every resample_every iterations a share
# of the points is drawn from n_candidates uniform points with p ~ eps^k / mean(eps^k) + c
name: rad
n_collocation: 1024
resample_every: 500
n_boundary: 512
share: 0.5
k: 1.0
c: 1.0
n_candidates: 8192
keep_snapshots: 4
