# As babbler.yaml, but 250 frames a cycle: with the nodes' own frames, just about all the bus.
faults:
  arbitration: true
  attackers:
    - {kind: babbler, per_cycle: 250}
