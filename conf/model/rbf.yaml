# Gaussian radial basis first layer (trainable centres and widths; centres on a Sobol' set over the
# normalized domain, widths at the mean nearest-centre distance), then a tanh MLP
name: rbf
n_centres: 128
depth: 2
width: 64
activation: tanh
seed: 0
