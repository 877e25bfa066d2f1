"""The shared base every process imports: wire schema, typed config, link models, clocks,
sessions. It imports nothing above it (only the pure core, agent.core)."""
