# Welding procedure of the reference paper (Loukas et al., Materials & Design 2022,
# section 3.3 and Table 3.8): MAG pulsed, 1.2 mm solid wire, Ar/CO2 80/20, S275 plate,
# single-sided V-groove butt joints.
#
# Numbers from the paper are marked "paper"; numbers the paper does not give are
# marked "assumption" with the reason. The planner refuses a schedule that breaks a
# limit below.
name: paper_table_3_8
description: >-
  Multi-pass MAG procedure of Loukas et al. 2022: root pass, second pass, then the
  four Table 3.8 fill/cap parameter sets searched per layer.
source: Loukas et al. 2022, Table 3.8 and section 3.3; assumptions marked per key

fixed_passes:
  - name: root
    wire_feed_mm_s: 41.66            # paper
    travel_speed_mm_s: 2.0           # paper
    current_a: 90.0                  # assumption: Table 3.8's current/wire-feed line (131 A @ 68.3, 144 A @ 76.63 mm/s) extended to 41.66 mm/s
    voltage_v: 19.4                  # assumption: same linear extension of Table 3.8's voltages
    weave_width_mm: 0.0              # assumption: open root welded as a stringer (no weave) to keep the keyhole on the 2 mm gap
    note: paper root pass; current and voltage assumed (Table 3.8 trend)
  - name: second
    wire_feed_mm_s: 75.0             # paper
    travel_speed_mm_s: 5.0           # paper
    current_a: 141.5                 # assumption: interpolated on Table 3.8 (131 A @ 68.3, 144 A @ 76.63 mm/s)
    voltage_v: 21.8                  # assumption: interpolated on Table 3.8 (21.3 V, 21.9 V)
    note: paper second (hot) pass; current and voltage interpolated from Table 3.8

parameter_sets:                      # paper, Table 3.8
  - {name: Wc1, travel_speed_mm_s: 5.0, wire_feed_mm_s: 76.63, current_a: 144.0, voltage_v: 21.9, note: paper Table 3.8}
  - {name: Wc2, travel_speed_mm_s: 5.0, wire_feed_mm_s: 68.3, current_a: 131.0, voltage_v: 21.3, note: paper Table 3.8}
  - {name: Wc3, travel_speed_mm_s: 5.5, wire_feed_mm_s: 76.63, current_a: 144.0, voltage_v: 21.9, note: paper Table 3.8}
  - {name: Wc4, travel_speed_mm_s: 5.5, wire_feed_mm_s: 68.3, current_a: 131.0, voltage_v: 21.3, note: paper Table 3.8}

process:
  arc_efficiency: 0.8                # EN 1011-1 thermal efficiency factor k for MAG (135)
  weaving_factor_mm: 2.0             # paper (delta = 2 mm)
  weave_frequency_hz: 2.0            # assumption: typical pendulum weave for 5 mm/s travel
  reinforcement_mm: 1.0              # paper ("total height above specimen of 1 mm")
  cap_toe_overlap_mm: 1.0            # assumption: cap wets 1 mm of each top surface past the groove edge
  trim_cap_travel_speed: true        # cap passes may deviate from the nominal travel speed to deposit exactly the remaining area...
  cap_heat_input_band: 0.25          # ...keeping the heat input within +/-25 % of the set's nominal (EN ISO 15614-1 qualification range) and the limits

torch:
  travel_angle_deg: 10.0             # paper (KUKA B = 80 deg: 10 deg forehand)
  side_work_angle_deg: 10.0          # assumption: outer passes tilt 10 deg toward their wall for sidewall fusion

bead_model:
  wire_diameter_mm: 1.2              # paper
  deposition_coefficient: 1.03       # paper (a_H)
  density_g_cm3: 7.85                # carbon steel (S275)
  aspect_ratio: 3.0                  # assumption: free GMAW bead width/height, typically 2.5-4
  neighbour_overlap: 0.3             # tangent-overlap result for parabolic beads (centre distance ~0.7 w)
  wall_overlap_mm: 0.5               # assumption: outer bead melts 0.5 mm into the bevel face
  max_layer_height_ratio: 1.3        # assumption: a cap layer at most 1.3x its beads' free height (bounds caps with trimmed travel speed)

limits:                              # ranges this procedure qualifies
  thickness_mm: [8.0, 20.0]          # paper: the profiler ROI encloses root faces of 8-20 mm plates
  groove_angle_deg: [60.0, 120.0]    # assumption: paper's trials used 86.8-120 deg
  root_gap_mm: [1.0, 3.0]            # assumption: open root with a keyhole needs a gap; paper's gaps 2.0-2.2 mm
  root_face_mm: [0.5, 3.0]           # assumption: paper's root faces 1.1-2.1 mm
  current_a: [80.0, 200.0]           # assumption: pulsed MAG 1.2 mm wire working range
  voltage_v: [16.0, 26.0]            # assumption
  travel_speed_mm_s: [1.5, 8.0]      # assumption: covers the paper's 2-5.5 mm/s and cap trimming
  wire_feed_mm_s: [30.0, 110.0]      # assumption: covers the paper's 41.66-76.63 mm/s
  heat_input_kj_mm: [0.2, 1.5]       # assumption: usual S275 multi-pass window (EN 1011-2 guidance)
