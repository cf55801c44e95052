"""Real-time fleet SIL (`uncap sim SCENARIO --realtime`): one OS process per vehicle node, the world
in its own process, all on real buses between processes, perception input through shared memory.

| file | what |
|---|---|
| supervisor.py | the parent: shared memory, children, start handshake, shutdown, metrics.json |
| world_proc.py | the world process, 10 Hz on the monotonic clock |
| node_proc.py | one VehicleNode process |
| buses.py | which physical bus each logical bus is (udp_multicast ports, vcan<k>) |
| publishers.py / shm_payloads.py / shm_perceivers.py | perception through shared memory |
| tap.py | the parent's bus tap: bus.log, bandwidth, bus load |
| node_faults.py | a fault plan in a node process: its bus faults, attack trace, stale peers |
| attacker_proc.py | one attacker of a fault plan (babbler, spoofer, replayer) as a process |
| attack_match.py / fault_metrics.py | attack frames to receive verdicts; the fault keys of metrics.json |
| metrics.py | the flat metrics from the processes' stats files |
| spec.py | the run description and the start handshake |
| command.py | `uncap sim --realtime` argument checks and summary |
| bench.py | `uncap bench --only fleet` |
"""
