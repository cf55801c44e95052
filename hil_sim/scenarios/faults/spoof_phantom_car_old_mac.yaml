# As spoof_phantom_car.yaml, but each spoofed report carries the helper's last captured trailer
# (freshness and MAC of a genuine OBJECT_REPORT).
faults:
  attackers:
    - {kind: spoofer, victim: 2, mode: old_mac, object: {x_m: -12.0, y_m: 0.0, speed_mps: 0.0}}
