# velocity only, at a fraction of the points (tracked individuals)
name: velocity_only
fraction: 0.5
