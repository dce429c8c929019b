name: fourier
depth: 3
width: 64
activation: tanh
n_features: 32
sigma: 0.25          # B ~ N(0, sigma^2) on coordinates normalized to [-1, 1]: smooth crowd fields want
                     # low frequencies; on the reference data natgrad's 150 iterations end at 0.73 % (alpha)
                     # with 0.25, 12 % with 0.5 and 92 % with 1.0 (docs/optimizers.md)
seed: 0
