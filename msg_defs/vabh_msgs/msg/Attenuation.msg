# The attenuation of each baseline resonance by one controller configuration, measured
# online by vabh_monitor (peak of the baseline over the peak of this configuration in
# the band around the resonance, as vabh analyze computes it).
std_msgs/Header header
uint32 config_id
bool enabled
uint32 periods
uint32 baseline_config_id
# The baseline's resonances (Hz).
float64[] frequency_hz
float64[] measured_db
# The model's prediction for this configuration and loop delay (NaN without a model).
float64[] predicted_db
# One standard error of measured_db from the periods' spread (NaN under 2 periods).
float64[] std_error_db
# measured_db minus the previous configuration's last estimate (NaN for the first).
float64[] change_db
# The configuration's parameters as a JSON object (name -> value).
string parameters
