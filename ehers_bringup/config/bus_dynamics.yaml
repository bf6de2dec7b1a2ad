# bus_dynamics node: stepping settings (SI). The bus model's parameters are in
# ehers_vehicle/config/bus_12m.yaml (same node; both files are passed, this one last). The episode
# conditions (speed_mps, road_class, duration_s, warmup_s, step_s, seed, road_model, comfort_k) default to
# ehers_interfaces.conditions.EpisodeConditions, the same defaults as `ehers episode`; set them here or over the
# parameter services to change them.
bus_dynamics:
  ros__parameters:
    mode: "lockstep"                # or "realtime" (wall-clock pacing for HIL)
    step_timeout_s: 5.0             # lockstep: longest wait for a step's road and damper force
    ready_timeout_s: 20.0           # longest wait for the nodes' /episode/ready and topic matching
    realtime_wait_fraction: 0.8     # realtime: share of a step spent waiting for its inputs
    realtime_priority: 0            # realtime: SCHED_FIFO priority 1..99 of the process's threads (root or CAP_SYS_NICE); 0: normal
