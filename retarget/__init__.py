"""retarget/: maps mocap skeletons onto the MuJoCo characters (issue 3; not implemented yet)."""
