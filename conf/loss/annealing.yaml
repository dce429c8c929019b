# learning-rate annealing (Wang, Teng and Perdikaris 2021): every `every` iterations the data, ic and
# bc weights move towards max|grad(w_pde L_pde)| / mean|grad L_k| with rate alpha
name: annealing
weights: {data: 1.0, pde: 1.0, ic: 1.0, bc: 1.0}   # the starting weights
every: 10
alpha: 0.1
reference: pde
