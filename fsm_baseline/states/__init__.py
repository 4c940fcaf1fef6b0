"""The planner's states, one module per behaviour group (paper §IV)."""
