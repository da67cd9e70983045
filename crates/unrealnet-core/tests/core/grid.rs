use unrealnet_core::grid::GridSpec;

#[test]
fn default_grid_is_the_papers_7m_at_5cm() {
    let g = GridSpec::default();
    assert_eq!(g.cells_per_side(), 140);
    assert_eq!(g.cell_size_m(), 0.05);
    assert_eq!(GridSpec::new(7.0, 0.05).unwrap(), g);
}

#[test]
fn cell_zero_zero_is_front_left_and_centres_round_trip() {
    let g = GridSpec::new(2.0, 0.1)
        .unwrap()
        .centred_at([10.0, -3.0])
        .unwrap();
    // front-left corner: largest x, largest y
    let [x, y] = g.cell_centre(0, 0);
    assert!(
        (x - 10.95).abs() < 1e-9 && (y - (-2.05)).abs() < 1e-9,
        "{x} {y}"
    );
    for r in 0..g.cells_per_side() {
        for c in 0..g.cells_per_side() {
            let [x, y] = g.cell_centre(r, c);
            assert_eq!(g.cell_of(x, y), Some((r, c)));
        }
    }
    assert_eq!(g.cell_of(11.01, -3.0), None);
    assert_eq!(g.cell_of(10.0, -1.99), None);
}

#[test]
fn bad_grids_are_refused_with_the_field_named() {
    let e = GridSpec::new(7.0, 0.03).unwrap_err().to_string();
    assert!(e.contains("extent_m") && e.contains("whole number"), "{e}");
    let e = GridSpec::new(7.0, -1.0).unwrap_err().to_string();
    assert!(e.contains("cell_size_m"), "{e}");
    let e = GridSpec::new(1000.0, 0.01).unwrap_err().to_string();
    assert!(e.contains("cells_per_side"), "{e}");
}

#[test]
fn ros_layout_puts_min_corner_first_and_x_along_rows() {
    let g = GridSpec::new(0.3, 0.1).unwrap(); // 3 x 3
    // value = row * 3 + col in our layout
    let ours: Vec<usize> = (0..9).collect();
    let ros = g.to_ros_layout(&ours);
    // ROS index 0: min x (last row), min y (last col) -> ours (2, 2) = 8
    assert_eq!(ros[0], 8);
    // ROS index 1: one step along +x -> row 1, col 2 = 5
    assert_eq!(ros[1], 5);
    // ROS index 3: one step along +y -> row 2, col 1 = 7
    assert_eq!(ros[3], 7);
    let o = g.ros_origin_xy_m();
    assert!(
        (o[0] + 0.15).abs() < 1e-12 && (o[1] + 0.15).abs() < 1e-12,
        "{o:?}"
    );
}
