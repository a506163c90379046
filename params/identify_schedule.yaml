# The identification run: the VABH off, one period to settle, then five whole periods
# (the spread of the periods is each line's noise estimate). 60 s at 100 kHz.
- {name: open_loop, set: {enabled: false}, settle_s: 10.0, periods: 5}
