# every field except in a time window
name: gap
window: [1.0, 2.0]
