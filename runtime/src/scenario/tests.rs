use super::*;

fn error_field(text: &str) -> String {
    match Scenario::from_toml(text, "test").and_then(|s| s.resolve().map(|_| ())) {
        Err(e) => e.field().map_or(format!("other: {e}"), str::to_string),
        Ok(()) => "accepted".to_string(),
    }
}

/// The default scenario with `line` added to its `[controller]` section (an override).
fn with_controller(line: &str) -> String {
    default_with("[controller]\n", &format!("[controller]\n{line}\n"))
}

fn default_with(find: &str, replace: &str) -> String {
    assert!(
        DEFAULT_SCENARIO_TOML.contains(find),
        "{find} not in default"
    );
    DEFAULT_SCENARIO_TOML.replacen(find, replace, 1)
}

#[test]
fn the_default_scenario_resolves() {
    let r = Scenario::builtin_default().resolve().unwrap();
    assert_eq!(r.robot_count(), 3);
    assert_eq!(r.object_vertices.len(), 3);
    assert_eq!(r.robot_footprint_vertices.len(), 4);
    assert_eq!(r.robot_starts.len(), 3);
    assert_eq!(r.latency_ticks, 10);
}

#[test]
fn resolved_scenarios_round_trip_through_toml() {
    let s = Scenario::builtin_default();
    assert_eq!(Scenario::from_toml(&s.to_toml(), "round trip").unwrap(), s);
}

#[test]
fn bad_values_name_their_field() {
    assert_eq!(
        error_field(&default_with("count = 3", "count = 2")),
        "robots.count"
    );
    assert_eq!(
        error_field(&with_controller("delta2_m = -0.01")),
        "controller.delta2_m"
    );
    assert_eq!(
        error_field(&default_with("budget_ms = 1.0", "budget_ms = 9.0")),
        "agents.budget_ms"
    );
    assert_eq!(
        error_field(&default_with("k1 = 0.12", "k1 = nan")),
        "controller.k1"
    );
}

#[test]
fn non_convex_objects_are_rejected() {
    let text = default_with(
        "shape = { kind = \"regular\", sides = 3, circumradius_m = 0.3 }",
        "shape = { kind = \"polygon\", vertices = [[0, 0], [1, 0], [0.2, 0.2], [0, 1]] }",
    );
    assert_eq!(error_field(&text), "object.shape");
}

#[test]
fn unknown_keys_are_rejected() {
    let text = default_with("[goal]", "[goal]\nspeed = 3");
    let err = Scenario::from_toml(&text, "test").unwrap_err();
    assert!(err.to_string().contains("speed"), "{err}");
}

/// `count` disc robots of radius `r` on an arc of radius 1 m about the object, neighbours
/// `gap` apart (negative: overlapping) along the chord.
fn disc_arc(count: usize, r: f64, gap: f64) -> Scenario {
    let mut s = Scenario::builtin_default();
    s.robots.count = count;
    s.robots.footprint = ShapeSpec::Disc { radius_m: r };
    let step = 2.0 * ((2.0 * r + gap) / 2.0).asin();
    s.robots.start = StartSpec::Arc {
        radius_m: 1.0,
        from_deg: 0.0,
        to_deg: (step * (count - 1) as f64).to_degrees(),
    };
    s
}

#[test]
fn twenty_three_disc_robots_overlapping_by_a_centimetre_are_refused_naming_the_start() {
    let err = disc_arc(23, 0.1, -0.01).resolve().unwrap_err();
    let ScenarioError::StartOverlap {
        field,
        a,
        b,
        overlap_mm,
        tolerance_mm,
    } = &err
    else {
        panic!("expected a start overlap, got {err}");
    };
    assert_eq!(field, "robots.start");
    assert_eq!((a.as_str(), b.as_str()), ("robot 0", "robot 1"));
    assert!((overlap_mm - 10.0).abs() < 1e-6, "{overlap_mm}");
    assert_eq!(*tolerance_mm, 1.0);
    let text = err.to_string();
    for part in ["robots.start", "robot 0 and robot 1", "10.0 mm", "1 mm"] {
        assert!(text.contains(part), "{part:?} missing from {text}");
    }
}

#[test]
fn disc_robots_that_only_touch_resolve() {
    let r = disc_arc(23, 0.1, 0.0).resolve().unwrap();
    assert_eq!(r.robot_count(), 23);
    // Within the tolerance.
    disc_arc(23, 0.1, -0.0009).resolve().unwrap();
}

#[test]
fn a_robot_starting_inside_the_object_is_refused_naming_its_pose() {
    let mut s = Scenario::builtin_default();
    s.robots.start = StartSpec::Poses {
        poses: vec![[0.0, 0.0, 0.0], [3.0, 3.0, 0.0], [3.0, -3.0, 0.0]],
    };
    let err = s.resolve().unwrap_err();
    assert_eq!(err.field(), Some("robots.start.poses[0]"), "{err}");
    assert!(err.to_string().contains("the object and robot 0"), "{err}");
}

#[test]
fn a_robot_starting_across_a_wall_is_refused_naming_the_wall() {
    let mut s = Scenario::builtin_default();
    s.robots.start = StartSpec::Poses {
        poses: vec![[1.0, 0.0, 0.0], [3.0, 3.0, 0.0], [3.0, -3.0, 0.0]],
    };
    s.world.walls = vec![WallSpec {
        from: [1.0, -1.0],
        to: [1.0, 1.0],
    }];
    let err = s.resolve().unwrap_err();
    assert_eq!(err.field(), Some("robots.start.poses[0]"), "{err}");
    assert!(err.to_string().contains("wall 0"), "{err}");
}

#[test]
fn zero_length_walls_are_refused() {
    let mut s = Scenario::builtin_default();
    s.world.walls = vec![WallSpec {
        from: [4.0, 4.0],
        to: [4.0, 4.0],
    }];
    assert_eq!(s.resolve().unwrap_err().field(), Some("world.walls[0]"));
}

#[test]
fn the_delta_band_is_the_controllers_rule_reported_on_the_scenario_field() {
    let err = Scenario::from_toml(&with_controller("delta1_m = 0.01"), "t")
        .unwrap()
        .resolve()
        .unwrap_err();
    assert_eq!(err.field(), Some("controller.delta1_m"));
    let ScenarioError::Controller { source, .. } = &err else {
        panic!("expected the controller's error, got {err}");
    };
    assert!(matches!(source, ConfigError::Thresholds { .. }), "{source}");
    assert_eq!(
        error_field(&with_controller("delta2_m = nan")),
        "controller.delta2_m"
    );
}

#[test]
fn an_override_of_delta1_above_the_pair_error_bound_is_refused_naming_it() {
    let err = Scenario::from_toml(&with_controller("delta1_m = -0.015"), "t")
        .unwrap()
        .resolve()
        .unwrap_err();
    assert_eq!(err.field(), Some("controller.delta1_m"), "{err}");
    assert!(matches!(err, ScenarioError::Margins { .. }), "{err}");
    assert!(err.to_string().contains("eps_pair"), "{err}");
}

#[test]
fn an_override_of_delta2_below_touching_is_refused_naming_it() {
    let err = Scenario::from_toml(&with_controller("delta2_m = -0.5"), "t")
        .unwrap()
        .resolve()
        .unwrap_err();
    assert_eq!(err.field(), Some("controller.delta2_m"), "{err}");
    assert!(err.to_string().contains("jamming guard"), "{err}");
}

#[test]
fn an_override_inside_the_rules_is_used() {
    let r = Scenario::from_toml(&with_controller("delta2_m = -0.2"), "t")
        .unwrap()
        .resolve()
        .unwrap();
    assert_eq!(r.controller_config().delta2, -0.2);
    assert_eq!(r.controller_config().delta1, r.margins.delta1);
}

#[test]
fn a_zero_object_omega_max_is_refused() {
    assert_eq!(
        error_field(&default_with(
            "object_omega_max_rps = 1.0",
            "object_omega_max_rps = 0.0"
        )),
        "controller.object_omega_max_rps"
    );
}

#[test]
fn noisier_perception_derives_a_band_further_below_zero() {
    let quiet = Scenario::builtin_default().resolve().unwrap();
    let mut s = Scenario::builtin_default();
    s.perception.position_std_m = 0.012;
    s.perception.latency_ms = 40.0;
    let noisy = s.resolve().unwrap();
    let (q, n) = (quiet.controller_config(), noisy.controller_config());
    assert!(
        n.delta1 + n.hysteresis < q.delta1 + q.hysteresis - 0.04,
        "{n:?} vs {q:?}"
    );
    assert!(noisy.margins.eps_pair > quiet.margins.eps_pair);
}

#[test]
fn a_team_reduced_below_the_feasible_size_gets_a_stated_reason() {
    // Square-4's three survivors are infeasible by only 0.4 mm of G, below the winding test's
    // resolution (docs/architecture.md 4.9), so the stated case is the rod against full
    // rotation, whose smallest team the test names.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/rod-full-rotation.toml");
    let r = Scenario::from_file(&path).unwrap().resolve().unwrap();
    let min = r.feasibility(r.robot_count()).min_robots.unwrap();
    assert!(r.infeasible_reason(min).is_none());
    let reason = r
        .infeasible_reason(3)
        .expect("3 discs cannot cage the rod against full rotation");
    assert!(
        reason.starts_with("infeasible: 3 robots of footprint disc"),
        "{reason}"
    );
    assert!(
        reason.contains(&format!("at least {min} robots")),
        "{reason}"
    );
    let square = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/square-4.toml");
    let r = Scenario::from_file(&square).unwrap().resolve().unwrap();
    assert!(r.infeasible_reason(4).is_none());
}

#[test]
fn a_polygonal_footprint_must_contain_the_robot_reference_point() {
    let mut s = Scenario::builtin_default();
    s.robots.footprint = ShapeSpec::Polygon {
        vertices: vec![[0.05, -0.05], [0.15, -0.05], [0.15, 0.05], [0.05, 0.05]],
    };
    let err = s.resolve().unwrap_err();
    assert_eq!(err.field(), Some("robots.footprint"), "{err}");
}

#[test]
fn the_shipped_scenarios_resolve() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::from_file(&path).unwrap();
            // The band is derived, never hand-set, in what we ship.
            assert_eq!(s.controller.delta1_m, None, "{}", path.display());
            assert_eq!(s.controller.delta2_m, None, "{}", path.display());
            let r = s
                .resolve()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(
                r.infeasible_reason(r.robot_count()).is_none(),
                "{}: the whole team must be able to cage",
                path.display()
            );
            count += 1;
        }
    }
    assert!(count >= 5, "only {count} scenarios in {}", dir.display());
}

#[test]
fn the_rod_needs_a_dense_team_against_full_rotation_and_the_reason_names_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/rod-full-rotation.toml");
    let s = Scenario::from_file(&path).unwrap();
    assert_eq!(s.controller.closure, ClosureMode::FullRotation);
    let full = s.resolve().unwrap();
    assert!(full.infeasible_reason(full.robot_count()).is_none());
    let min = full
        .feasibility(full.robot_count())
        .min_robots
        .expect("a team of up to 64 cages the rod");
    assert!(min > 3 && min <= full.robot_count(), "{min}");
    let reason = full
        .infeasible_reason(min - 1)
        .expect("one robot fewer than the minimum cannot cage the rod against full rotation");
    assert!(reason.contains("against full rotation"), "{reason}");
    assert!(
        reason.contains(&format!("at least {min} robots")),
        "{reason}"
    );
    // The bounded mode needs far fewer: the rod's length helps every pair along it.
    let mut bounded = s.clone();
    bounded.controller.closure = ClosureMode::Bounded;
    let b = bounded.resolve().unwrap();
    assert!(b.feasibility(min - 1).feasible);
    assert!(b.feasibility(b.robot_count()).min_robots < Some(min));
    // The slot ring is the same in both modes: it was sized on the least width already.
    assert_eq!(b.margins.slot_radius, full.margins.slot_radius);
}

#[test]
fn an_unknown_closure_mode_is_refused() {
    let text = Scenario::builtin_default()
        .to_toml()
        .replace("closure = \"bounded\"", "closure = \"sometimes\"");
    assert!(text.contains("sometimes"));
    assert!(Scenario::from_toml(&text, "test").is_err());
}

#[test]
fn the_default_trio_against_full_rotation_is_not_ruled_out_and_a_pair_is_told_three() {
    // The old bound (a ring of chords against the perimeter) called the trio infeasible; it
    // was unsound, and the winding test finds no proof that three rectangles cannot claim.
    let mut s = Scenario::builtin_default();
    s.controller.closure = ClosureMode::FullRotation;
    let r = s.resolve().unwrap();
    assert_eq!(r.infeasible_reason(r.robot_count()), None);
    assert_eq!(r.feasibility(3).min_robots, Some(3));
    let reason = r.infeasible_reason(2).expect("two robots never cage");
    assert!(reason.contains("at least 3 robots are needed"), "{reason}");
}
