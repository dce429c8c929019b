# The score test against the null twins (crowd_pinn/diagnosis/selection.py): a candidate's score on the data, less
# the twins' mean, over the twins' spread is Student-t with diagnosis.twins - 1 degrees of freedom under the null.
name: score
false_alarm: 0.05       # the probability that a diagnosis of data without an effect selects one (Bonferroni over the
                        # candidates of a round)
max_effects: 2          # stop after this many effects; each further one is tested against the model with the effects
                        # kept so far
per_round: 1            # effects selected from one fitted state: 1 refits each and tests the next on the refit's own
                        # residual against its own twins (pipeline.py further_rounds)
