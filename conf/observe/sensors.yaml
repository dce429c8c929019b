# a few small areas observed at all times (cameras over a corridor)
name: sensors
boxes:
  - [[3.0, 5.0], [2.0, 4.0]]
  - [[9.0, 11.0], [6.0, 8.0]]
  - [[15.0, 17.0], [2.0, 4.0]]
