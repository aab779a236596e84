# Kamppi Chapel, Helsinki (OSM way 185401488) and its OSM neighbours and trees set on real
# terrain that rises about 9 m across the footprint: the Jacksboro Fault DEM (Tennessee, in
# matplotlib's sample data), moved here; dem.tif is that ground, the 1 m DSM
# includes it. OSM data (c) OpenStreetMap contributors, ODbL 1.0; see examples/sites/README.md.
name: helsinki-kamppi-slope
origin: {lat: 60.16944441, lon: 24.93592682, alt: 14.773}  # the building's lowest ground point; heights are above it
building: building.geojson
mesh: dsm.obj
mesh_crs: "EPSG:3067"
mesh_offset: [385472.0, 6672072.0, 0.0]
dem: dem.tif  # the ground, same vertical datum as origin.alt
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
