# A babbling node floods 64-byte frames with ID 0x0 (wins every arbitration), 200 a cycle (about
# 60 % of the bus), with the bus's capacity modelled (arbitration order, exact frame lengths).
faults:
  arbitration: true
  attackers:
    - {kind: babbler, per_cycle: 200}
