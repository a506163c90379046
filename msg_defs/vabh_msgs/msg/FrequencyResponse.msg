# The FRF acceleration / excitation of one controller configuration, estimated online
# by vabh_monitor: at the multisine's lines over the whole periods so far (or H1 over a
# sliding window of Welch segments), the configuration's settling dropped.
# header.stamp is the (simulated) time of the last sample averaged.
std_msgs/Header header
uint32 config_id
bool enabled
# "multisine" or "h1"
string method
# Periods (multisine) or update windows (h1) averaged.
uint32 periods
# The samples averaged: first, and one past the last.
uint64 first_sample
uint64 end_sample
float64[] frequency_hz
# |a / f| in m/s^2 per N, and the same in dB re 1 m/s^2/N (for plots).
float64[] magnitude
float64[] magnitude_db
float64[] phase_deg
# H1: the ordinary coherence; multisine: its analogue from the periods' spread
# (1 for one period: no spread to measure).
float64[] coherence
# The baseline's magnitude in dB on the same frequencies (empty before there is one).
float64[] baseline_magnitude_db
# The model's prediction for this configuration in dB (empty without one).
float64[] predicted_magnitude_db
