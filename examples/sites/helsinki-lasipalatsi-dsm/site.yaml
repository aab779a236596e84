# Lasipalatsi, Helsinki (OSM way 8035238): an L-shaped block, height 6.5 m assumed (not in OSM),
# its neighbours and street trees 1-3 m from its walls, as a 1 m DSM (ETRS-TM35FIN), the only
# obstacle data. Ground: assumed, -0.7..+1 m around the building, falling about 3 m to the edge.
# Data (c) OpenStreetMap contributors, ODbL 1.0; see examples/sites/README.md.
name: helsinki-lasipalatsi-dsm
origin: {lat: 60.17034322, lon: 24.93664128, alt: 15.000}  # 0.7 m above the building's lowest ground point; heights are above it
building: building.geojson
mesh: dsm.obj
mesh_crs: "EPSG:3067"
mesh_offset: [385512.0, 6672162.0, 0.0]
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
