# A spoofer that claims to be the helper (node 2) and reports, every cycle, a car standing in the
# right lane just before the merge point M (x = 0): the lane the hw_merge ego wants. No MAC.
faults:
  attackers:
    - {kind: spoofer, victim: 2, mode: no_mac, object: {x_m: -12.0, y_m: 0.0, speed_mps: 0.0}}
