# Forward stepwise selection by fixed multiples of the noise floor (crowd_pinn/diagnosis/selection.py), the rule
# before the score test; it states no false-alarm rate.
name: stepwise
significance: 0.1       # a candidate must remove at least this many noise floors of residual energy
min_explained: 0.1      # ... and explain at least this fraction of the base residual
null_factor: 5.0        # ... and at least this multiple of the fraction it explains on the null twin
max_effects: 2          # stop after this many effects
per_round: 2            # all of them selected from the base fit's state and refitted together
