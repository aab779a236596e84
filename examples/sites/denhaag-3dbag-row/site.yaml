# 3D BAG NL.IMBAG.Pand.0518100000245482 (The Hague): a terraced house, neighbours attached on two
# sides, 2.9 m and 4.3 m gaps elsewhere, as a 0.5 m DSM of the LoD2.2 roofs (RD New, NAP), with
# neighbour prisms. Ground: h_maaiveld interpolated plus an assumed 0.6 m undulation.
# 3D BAG by TU Delft, CC-BY 4.0.
name: denhaag-3dbag-row
origin: {lat: 52.05050758, lon: 4.31321653, alt: 0.264}  # the building's lowest ground point; heights are above it
building: building.geojson
obstacles: obstacles.geojson
mesh: dsm.obj
mesh_crs: "EPSG:28992"
mesh_offset: [81332.0, 451900.0, 0.0]
camera: {preset: dji-mavic-3}
drone:
  flight_time_s: 1500
  battery_reserve: 0.25
plan:
  k: 3
  distance_m: 8
  min_clearance_m: 2
  gps_error_m: 1
