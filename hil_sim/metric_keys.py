"""The flat keys of every run's metrics.json (issue 7); other tools read these names."""

RUN_KEYS = ("scenario", "method", "seed")
METRIC_KEYS = (
    "driving_score", "route_completion", "infraction_penalty",  # percent, CARLA leaderboard 1.0
    "collisions", "min_distance_m",
    "total_bandwidth_kb", "frames_sent", "bus_load_mean", "bus_load_peak",
    "perception_confidence", "perception_ig", "decision_confidence", "decision_ig",
    "deadline_misses", "cycle_jitter_p99_ms", "planner_latency_p50_ms", "planner_latency_p99_ms",
    "shield_overrides",
)
ALL_KEYS = RUN_KEYS + METRIC_KEYS
METHODS = ("no_comm", "broadcast_text", "no_spare", "images", "uncap")
# issue 8: fault and attack figures, flat in every run's metrics.json (definitions: hil_sim/sil/run_metrics.py)
FAULT_KEYS = (
    "rx_rejected", "fault_frames_dropped", "fault_frames_delayed",
    "attack_frames_sent", "attack_frames_delivered", "attack_frames_accepted", "attack_fraction_rejected",
    "stale_peer_max_age_periods",
)
