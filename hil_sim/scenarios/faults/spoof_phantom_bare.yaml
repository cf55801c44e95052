# A spoofer that claims to be the helper (node 2) with a BARE of a vehicle standing at the merge
# point: SPARE never selects a standing peer, so the ego stops asking the real helper.
faults:
  attackers:
    - {kind: spoofer, victim: 2, mode: no_mac, per_cycle: 2, bare: {x_m: -12.0, y_m: 0.0, speed_mps: 0.0}}
