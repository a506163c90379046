# A run with runtime sets (docs/guides/bench-and-simulate.md's `vabh bench|simulate --schedule`, block loop or
# --loop rt): the plant alone, the nominal VABH, then its wedge at 50 % damping, each one settling
# second and one whole period of params/nominal.yaml's 10 s multisine (33 s simulated).
- {name: plant, set: {enabled: false}, settle_s: 1.0, periods: 1}
- {name: nominal, set: {enabled: true}, settle_s: 1.0, periods: 1}
- {name: damped wedge, set: {abh.damping_ratio: 0.5}, settle_s: 1.0, periods: 1}
