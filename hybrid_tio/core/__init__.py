"""Ground floor: conventions, sequence format, trajectories, I/O."""
