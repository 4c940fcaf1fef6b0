"""The AnnieWAY behaviour planner: HSM engine, behaviour states, managers and free-space planners."""
