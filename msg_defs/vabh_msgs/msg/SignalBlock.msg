# A block of consecutive samples of one signal.
# header.stamp is the (simulated) time of the first sample.
std_msgs/Header header
# Index of the first sample since the start of the run (sample n is at n / sample_rate).
uint64 first_sample
# Sample rate (Hz).
float64 sample_rate
# Samples in SI units (N for forces, m/s^2 for accelerations).
float64[] data
