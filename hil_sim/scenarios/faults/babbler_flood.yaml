# As babbler.yaml, but 400 frames a cycle: more than the bus can carry.
faults:
  arbitration: true
  attackers:
    - {kind: babbler, per_cycle: 400}
