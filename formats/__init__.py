"""formats: the files mapfly reads and writes — boOX (maps, agents, schedules), YAML scenes, Crazyswarm CSV and
the bundle (its manifest is a typed dataclass that is its own schema)."""
