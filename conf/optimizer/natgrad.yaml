# energy natural gradient: d = -(G_S + damping I)^-1 grad L / 2 on a Gramian of `rows` sampled
# residual rows (kernel form), step size by a backtracking line search. float64 (damping values
# this small mean nothing in float32). Its own iteration budget: optimizer.iterations.
name: natgrad
dtype: float64
iterations: 1000
log_every: 10
rows: 1024
damping: 1.0e-3
damping_decay: 0.995
damping_min: 1.0e-10
scale_physical: false   # true: Marquardt's scaling of the physical parameters' damping (second_order.physical_column_scales)
max_log_step: 0.5       # with scale_physical: the largest change of a physical parameter's log in one step (the whole step shrinks)
