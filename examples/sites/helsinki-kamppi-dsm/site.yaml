# Kamppi Chapel, Helsinki (OSM way 185401488, height 12.13 m) as a 0.5 m DSM of the OSM buildings
# and trees around it; the DSM (local ENU) is the only obstacle data. Ground: assumed undulation.
# Data (c) OpenStreetMap contributors, ODbL 1.0; see examples/sites/README.md.
name: helsinki-kamppi-dsm
origin: {lat: 60.16944441, lon: 24.93592682, alt: 14.732}  # the building's lowest ground point; heights are above it
building: building.geojson
mesh: dsm.obj  # local ENU metres about the origin, heights above origin.alt
level_height_m: 3.2
camera: {preset: dji-phantom-4-pro}
drone:
  flight_time_s: 1500
  battery_reserve: 0.25
plan:
  k: 3
  distance_m: 8
  min_clearance_m: 2
  gps_error_m: 1.5
