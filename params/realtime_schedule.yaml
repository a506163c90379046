# One segment (a realtime-paced loop cannot be held at a boundary): the nominal VABH from
# the start, one settling second and one whole period of the 10 s multisine (11 s). With
# no configuration off in the run, `vabh analyze` compares it with the model's plant.
- {name: nominal, set: {enabled: true}, settle_s: 1.0, periods: 1}
