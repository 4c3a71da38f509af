# Geometry of the PI SpaceFAB SF-3000 BS (3-PPSR hexapod) for qpucm.robots.spacefab_geometry.
#
# PROVENANCE: the topology (3 legs, each an XY stage + spherical joint + fixed strut +
# revolute joint) and the travel figures (50, 100, 12.7) mm / (10, 10, 10) deg come from the
# paper (notes, "The robot") and PI's public description of the SF-3000 BS. Every DIMENSION
# below is a PLACEHOLDER chosen by qpucm so that the pure-axis reach comes close to those
# figures (see README.md); replace them with the datasheet/CAD values of your robot.
#
# Units: lengths in mm, angles in deg, speeds in mm/s (converted to SI on load).
# Frames: base B (z up, stage plane z = 0), platform P (parallel to B at home).
legs:
  - angle_deg: 30.0           # azimuth of the platform joint R_i about z_B (placeholder)
    base_radius_mm: 190.0     # radial distance of the stage centre (mid-stroke S_i) (placeholder)
    platform_radius_mm: 110.0 # radial distance of R_i in P (placeholder)
    strut_length_mm: 250.0    # |S_i - R_i| (placeholder)
    strut_tilt_deg: 18.6629   # strut angle from vertical at home; asin(80/250): purely radial
    stage_angle_deg: 0.0      # x actuator along x_B, y actuator along y_B (all legs alike)
    stroke_mm: [50.0, 100.0]  # full strokes of the (x, y) actuators = SF-3000 BS tx, ty travel
    speed_mm_s: [10.0, 10.0]  # speed limits of (x, y) (placeholder)
    branch: 1                 # +1: home assembly (S_i outward of R_i), -1: mirror
  - angle_deg: 150.0
    base_radius_mm: 190.0
    platform_radius_mm: 110.0
    strut_length_mm: 250.0
    strut_tilt_deg: 18.6629
    stage_angle_deg: 0.0
    stroke_mm: [50.0, 100.0]
    speed_mm_s: [10.0, 10.0]
    branch: 1
  - angle_deg: 270.0
    base_radius_mm: 190.0
    platform_radius_mm: 110.0
    strut_length_mm: 250.0
    strut_tilt_deg: 18.6629
    stage_angle_deg: 0.0
    stroke_mm: [50.0, 100.0]
    speed_mm_s: [10.0, 10.0]
    branch: 1
tool_mount:                   # P <- R_e: R_e at the platform centre, y_e = -z_P (tool points down)
  translation_mm: [0.0, 0.0, 0.0]
  rotvec_deg: [-90.0, 0.0, 0.0]
workspace:                    # SF-3000 BS travel, read as full ranges: half-ranges along P's axes
  translation_mm: [25.0, 50.0, 6.35]
  rotation_deg: [5.0, 5.0, 5.0]
