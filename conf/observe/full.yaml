# every field at every training point (the paper)
name: full
