# DARPA final-event style: not getting stuck matters more than comfort.
drive_progress_timeout_s: 15.0
intersection_progress_timeout_s: 40.0
blockade_standstill_s: 8.0
