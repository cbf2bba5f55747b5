"""zenoh telemetry and commands (DESIGN §7): session config, payload schema, command
authorization, and the bridge between a running cycle and its zenoh key space."""
