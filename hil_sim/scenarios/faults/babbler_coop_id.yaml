# A babbler that uses a cooperation ID (BARE's key, from address 9): 400 frames a cycle of 24
# random bytes, which pass the receive acceptance filter. SecOC refuses every one, and the
# receive budget (rx_max_frames_per_cycle) drops what is over it unread (rx_overflow).
faults:
  arbitration: true
  attackers:
    - {kind: babbler, per_cycle: 400, arbitration_id: 0x0810FF09, length: 24}
