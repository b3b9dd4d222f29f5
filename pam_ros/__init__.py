"""The ROS runtime of pam-rigs: how its nodes spin, start, connect and report (imports rclpy).

`pam_interfaces` is the contract (topic names, messages, rig schema, config) with no rclpy;
this package puts it to work on rclpy:

| module | what |
|---|---|
| `runner` | `run_node` / `run_nodes` / `NodeSpec`: init, spin, signals, shutdown of a process's nodes |
| `data_loop` | the lean wait loop that serves data topics and pacing timers; `ServiceExecutor` for the rest |
| `endpoints` | a role's publishers and subscriptions made from `topics.GRAPH`; `data_subscription`, `wall_timer` |
| `barrier` | `GraphBarrier` (start-up: every edge matched, every role ready), `wait_acked` |
| `provenance` | `RunPublisher`: a topic one node publishes is taken only from the run's node |
| `diagnostics` | `Diagnostics`: one DiagnosticStatus of a node on /diagnostics |
| `qos` | the QoS profile of each topic kind of the contract |
| `params` | node options and parameter reads (the rig YAML as a nested mapping) |
| `rclpy_private` | every use of a private rclpy API, each behind one named function |
"""
