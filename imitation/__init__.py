"""imitation/: batched MuJoCo simulation, the imitation task, MCP policies and PPO (issues 4-6;
not implemented yet)."""
