# A replayer that records the helper's (node 2) frames and sends each again 1 s later.
faults:
  attackers:
    - {kind: replayer, delay_s: 1.0, source: 2}
