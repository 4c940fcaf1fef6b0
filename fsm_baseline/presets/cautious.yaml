# Larger gaps, gentler braking, longer patience before recovery.
time_gap_s: 2.0
standstill_gap_m: 9.0
comfort_decel_mps2: 1.5
max_accel_mps2: 1.0
merge_gap_s: 12.0
drive_progress_timeout_s: 40.0
