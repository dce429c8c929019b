# neural-tangent-kernel weights (Wang, Yu and Perdikaris 2022): w_k = sum_j T_j / T_k, T_k the mean
# per-row trace of the term's NTK block, from `rows` random points per block every `every` iterations
name: ntk
weights: {data: 1.0, pde: 1.0, ic: 1.0, bc: 1.0}   # the starting weights
every: 100
rows: 64
seed: 0
