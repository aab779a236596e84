# 3D BAG NL.IMBAG.Pand.0503100000032970 (Delft, 5 LoD1.3 roof levels up to 19.4 m) with every
# LoD2.2 roof around it as a 0.5 m DSM (RD New, NAP). Ground: the buildings' h_maaiveld,
# interpolated, plus an assumed 0.8 m undulation. 3D BAG by TU Delft, CC-BY 4.0.
name: delft-3dbag-dsm
origin: {lat: 52.00628227, lon: 4.32236997, alt: -1.189}  # the building's lowest ground point; heights are above it
building: building.geojson
obstacles: obstacles.geojson
mesh: dsm.obj
mesh_crs: "EPSG:28992"
mesh_offset: [81886.0, 446972.0, 0.0]
camera: {preset: dji-mavic-3}
drone:
  flight_time_s: 1500
  battery_reserve: 0.25
plan:
  k: 3
  distance_m: 8
  min_clearance_m: 2
  gps_error_m: 1.5
