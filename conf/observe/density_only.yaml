# density only (head counts from cameras): the velocity terms carry no weight in the data loss
name: density_only
