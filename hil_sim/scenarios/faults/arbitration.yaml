# No fault: only the bus's capacity modelled (the baseline for the babbler runs).
faults:
  arbitration: true
