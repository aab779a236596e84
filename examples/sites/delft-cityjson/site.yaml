# NL.IMBAG.Pand.0503100000033964 in 3D BAG tile 901 (Delft, the Netherlands): a 33 x 25 m block,
# 12.6 m, given as CityJSON 2.0 (city.json, EPSG:7415 = RD New + NAP) with the 12 buildings
# within 40 m of it; the target is flown at its LoD2.2, the others are its neighbours.
# Data: 3D BAG by the 3D geoinformation group, TU Delft (CC-BY 4.0); see examples/sites/README.md.
name: delft-cityjson
building: city.json
building_id: NL.IMBAG.Pand.0503100000033964
neighbour_radius_m: 40
camera: {preset: dji-mavic-3}
drone:
  flight_time_s: 1500
  battery_reserve: 0.25
plan:
  k: 3
  distance_m: 8
  min_clearance_m: 2
  gps_error_m: 1.5
