# The shipped bag's schedule: the plant alone, then the nominal VABH.
- {name: plant, set: {enabled: false}, settle_s: 0.8, periods: 2}
- {name: nominal VABH, set: {enabled: true}, settle_s: 0.8, periods: 2}
