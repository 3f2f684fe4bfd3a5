"""What a user runs against a graph: the launcher, the recorder, the player, the run monitor, the topic and
node tools (introspect), the parameter and bridge clients and the live view. What a node runs on (the
executor, containers, node_main, QoS, parameters, conversions, the sample tap) is the rest of flexlink.ros."""
