//! Formation geometry (paper eq. 2) against direct computation.
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use uavbs::core::config::Problems;
use uavbs::core::formation::{
    all_pairs_overlaps, check_loose_coupling, parse_slots_csv, slots_around, FormationError,
    FormationShape,
};
use uavbs::core::geometry::{vec2, Vec2};

fn polygon(sides: usize, radius_m: f64, rotation_deg: f64) -> FormationShape {
    FormationShape::Polygon {
        sides,
        radius_m,
        rotation_deg,
    }
}

fn min_pair_distance(points: &[Vec2]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            best = best.min((points[i] - points[j]).norm());
        }
    }
    best
}

#[test]
fn papers_hexagon_has_radius_and_side_1500() {
    let offsets = polygon(6, 1500.0, 0.0).offsets().unwrap();
    assert_eq!(offsets.len(), 6);
    assert!(
        (offsets[0] - vec2(1500.0, 0.0)).norm() < 1e-9,
        "first vertex on +x"
    );
    for k in 0..6 {
        let next = offsets[(k + 1) % 6];
        assert!((offsets[k].norm() - 1500.0).abs() < 1e-9);
        assert!(
            ((offsets[k] - next).norm() - 1500.0).abs() < 1e-9,
            "side {k}"
        );
        // Counter-clockwise order: each vertex 60° after the previous one.
        let angle = offsets[k].y.atan2(offsets[k].x).rem_euclid(2.0 * PI);
        assert!(
            (angle - k as f64 * PI / 3.0).abs() < 1e-12,
            "vertex {k} at {angle}"
        );
    }
    let centre = vec2(1062.0, 1062.0);
    let slots = slots_around(centre, &offsets);
    for (slot, offset) in slots.iter().zip(&offsets) {
        assert_eq!(*slot, centre + offset);
        assert!(((slot - centre).norm() - 1500.0).abs() < 1e-9);
    }
}

#[test]
fn polygon_rotation_and_side_length() {
    let offsets = polygon(6, 1500.0, 30.0).offsets().unwrap();
    assert!((offsets[0] - vec2(1500.0 * 3f64.sqrt() / 2.0, 750.0)).norm() < 1e-9);
    // Side of a regular n-gon of circumradius R: 2R·sin(π/n).
    for sides in [1usize, 2, 3, 4, 5, 8, 12] {
        let offsets = polygon(sides, 100.0, 0.0).offsets().unwrap();
        assert_eq!(offsets.len(), sides);
        if sides >= 2 {
            let side = 200.0 * (PI / sides as f64).sin();
            assert!(((offsets[1] - offsets[0]).norm() - side).abs() < 1e-9);
        }
    }
}

#[test]
fn explicit_slots_are_returned_as_given() {
    let shape = FormationShape::Slots {
        offsets: vec![[1.0, 2.0], [-3.5, 0.0]],
    };
    assert_eq!(
        shape.offsets().unwrap(),
        vec![vec2(1.0, 2.0), vec2(-3.5, 0.0)]
    );
    assert_eq!(shape.slot_count(), Some(2));
}

#[test]
fn rings_have_their_counts_radii_and_even_spacing() {
    let shape = FormationShape::Rings {
        ring_radii_m: vec![0.0, 1000.0, 2500.0],
        counts: vec![1, 6, 15],
        rotation_deg: 0.0,
    };
    let offsets = shape.offsets().unwrap();
    assert_eq!(offsets.len(), 22);
    assert_eq!(shape.slot_count(), Some(22));
    assert_eq!(offsets[0], vec2(0.0, 0.0));
    for (ring, (start, count, radius)) in [(1usize, 6usize, 1000.0), (7, 15, 2500.0)]
        .into_iter()
        .enumerate()
    {
        let members = &offsets[start..start + count];
        assert!(
            (members[0] - vec2(radius, 0.0)).norm() < 1e-9,
            "ring {ring} starts on +x"
        );
        let chord = 2.0 * radius * (PI / count as f64).sin();
        for k in 0..count {
            assert!((members[k].norm() - radius).abs() < 1e-9);
            let gap = (members[(k + 1) % count] - members[k]).norm();
            assert!(
                (gap - chord).abs() < 1e-9,
                "ring {ring} gap {k}: {gap} vs {chord}"
            );
        }
    }
}

#[test]
fn lattice_is_hexagonal_and_ordered_by_distance() {
    let spacing = 500.0;
    let offsets = FormationShape::Lattice {
        spacing_m: spacing,
        count: 400,
    }
    .offsets()
    .unwrap();
    assert_eq!(offsets.len(), 400);
    assert_eq!(offsets[0], vec2(0.0, 0.0));
    // Shells of a hexagonal lattice: 6 points at a, 6 at √3·a, 6 at 2a.
    for (range, distance) in [(1..7, 1.0), (7..13, 3f64.sqrt()), (13..19, 2.0)] {
        for p in &offsets[range] {
            assert!((p.norm() - distance * spacing).abs() < 1e-9, "{p:?}");
        }
    }
    // The first shell, ties broken counter-clockwise from +x.
    for (k, p) in offsets[1..7].iter().enumerate() {
        let expected = vec2(
            spacing * (k as f64 * PI / 3.0).cos(),
            spacing * (k as f64 * PI / 3.0).sin(),
        );
        assert!((p - expected).norm() < 1e-9, "shell point {k}: {p:?}");
    }
    assert!(offsets
        .windows(2)
        .all(|w| w[0].norm() <= w[1].norm() + 1e-9));
    assert!((min_pair_distance(&offsets) - spacing).abs() < 1e-9);
    // Every point has lattice coordinates: y a multiple of a·√3/2, x a multiple of a/2.
    for p in &offsets {
        let row = p.y / (spacing * 3f64.sqrt() / 2.0);
        let half_steps = p.x / (spacing / 2.0);
        assert!((row - row.round()).abs() < 1e-9 && (half_steps - half_steps.round()).abs() < 1e-9);
        assert_eq!(
            (row.round() as i64 + half_steps.round() as i64).rem_euclid(2),
            0
        );
    }
    // Deterministic, and a smaller lattice is a prefix of a larger one.
    let small = FormationShape::Lattice {
        spacing_m: spacing,
        count: 37,
    }
    .offsets()
    .unwrap();
    assert_eq!(small[..], offsets[..37]);
}

#[test]
fn lattice_of_ten_thousand_has_unique_points() {
    let offsets = FormationShape::Lattice {
        spacing_m: 1000.0,
        count: 10_000,
    }
    .offsets()
    .unwrap();
    assert_eq!(offsets.len(), 10_000);
    let mut keys: Vec<(i64, i64)> = offsets
        .iter()
        .map(|p| {
            (
                (p.x * 2.0 / 1000.0).round() as i64,
                (p.y / 1000.0 * 1e3).round() as i64,
            )
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    assert_eq!(keys.len(), 10_000);
    // 10,000 hex cells of area a²·√3/2 cover a disc of radius ≈ 52.5 a.
    let farthest = offsets.last().unwrap().norm() / 1000.0;
    assert!((farthest - 52.5).abs() < 1.0, "farthest {farthest}");
}

#[test]
fn csv_parses_headers_comments_and_blank_lines() {
    let text = "x_m,y_m\n# the paper's first two vertices\n1500, 0\n\n  750 , 1299.0381 \n";
    assert_eq!(
        parse_slots_csv(text).unwrap(),
        vec![vec2(1500.0, 0.0), vec2(750.0, 1299.0381)]
    );
    assert_eq!(parse_slots_csv("-1e3,2").unwrap(), vec![vec2(-1000.0, 2.0)]);
}

#[test]
fn csv_errors_name_the_line() {
    let cases: [(&str, usize, &str); 6] = [
        ("1,2\n3\n", 2, "expected 2 fields"),
        ("x,y\n1,2\n1,abc\n", 3, "y = `abc`"),
        ("1,2,3", 1, "found 3"),
        ("1,2\n# ok\n\nNaN,4", 4, "x = `NaN`"),
        ("x,y\n", 1, "no `x,y` slot lines"),
        ("1,2\nx,y\n", 2, "x = `x`"),
    ];
    for (text, line, needle) in cases {
        match parse_slots_csv(text) {
            Err(err @ FormationError::CsvLine { line: got, .. }) => {
                assert_eq!(got, line, "{text:?}: {err}");
                let message = err.to_string();
                assert!(message.contains(&format!("line {line}")), "{message}");
                assert!(message.contains(needle), "{message} lacks {needle}");
            }
            other => panic!("{text:?}: expected a CSV line error, got {other:?}"),
        }
    }
}

#[test]
fn csv_shape_needs_the_caller_to_read_the_file() {
    let shape = FormationShape::SlotsCsv {
        path: "config/slots.csv".into(),
    };
    assert_eq!(shape.slot_count(), None);
    assert!(matches!(
        shape.offsets(),
        Err(FormationError::CsvNotLoaded { .. })
    ));
    let offsets = shape
        .offsets_with_reader(|path| {
            assert_eq!(path, "config/slots.csv");
            Ok("0,0\n10,0\n".to_string())
        })
        .unwrap();
    assert_eq!(offsets, vec![vec2(0.0, 0.0), vec2(10.0, 0.0)]);
    let err = shape
        .offsets_with_reader(|path| {
            Err(FormationError::CsvUnreadable {
                path: path.into(),
                reason: "not found".into(),
            })
        })
        .unwrap_err();
    assert!(err.to_string().contains("config/slots.csv"));
}

#[test]
fn check_reports_every_bad_field_with_its_key() {
    let cases: Vec<(FormationShape, Vec<&str>)> = vec![
        (
            polygon(0, -1.0, f64::NAN),
            vec!["f.sides", "f.radius_m", "f.rotation_deg"],
        ),
        (
            FormationShape::Slots {
                offsets: vec![[0.0, 0.0], [f64::INFINITY, 1.0]],
            },
            vec!["f.offsets[1]"],
        ),
        (FormationShape::Slots { offsets: vec![] }, vec!["f.offsets"]),
        (
            FormationShape::Rings {
                ring_radii_m: vec![100.0, 200.0],
                counts: vec![0],
                rotation_deg: 0.0,
            },
            vec!["f.counts", "f.counts[0]"],
        ),
        (
            FormationShape::Lattice {
                spacing_m: 0.0,
                count: 0,
            },
            vec!["f.spacing_m", "f.count"],
        ),
        (
            FormationShape::SlotsCsv { path: " ".into() },
            vec!["f.path"],
        ),
        (
            FormationShape::Lattice {
                spacing_m: 100.0,
                count: 2_000_000_000,
            },
            vec!["f.count"],
        ),
        (polygon(usize::MAX, 10.0, 0.0), vec!["f.sides"]),
    ];
    for (shape, keys) in cases {
        let mut problems = Problems::default();
        shape.check("f", &mut problems);
        let got: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(got, keys, "{shape:?}");
        assert!(problems.0.iter().all(|p| !p.allowed.is_empty()));
        // offsets() refuses the same shapes, naming the first field.
        match shape.offsets() {
            Err(FormationError::Invalid { field, .. }) => assert_eq!(format!("f.{field}"), keys[0]),
            other => panic!("{shape:?}: expected Invalid, got {other:?}"),
        }
    }
    let mut problems = Problems::default();
    FormationShape::default().check("f", &mut problems);
    assert!(problems.0.is_empty());
}

#[test]
fn config_form_is_tagged_by_shape() {
    #[derive(serde::Deserialize, Debug)]
    struct Wrapper {
        formation: FormationShape,
    }
    let parse = |text: &str| toml::from_str::<Wrapper>(text).map(|w| w.formation);
    assert_eq!(
        parse("formation = { shape = \"polygon\", sides = 6, radius_m = 1500 }").unwrap(),
        polygon(6, 1500.0, 0.0)
    );
    assert_eq!(
        parse("[formation]\nshape = \"lattice\"\nspacing_m = 900\ncount = 50").unwrap(),
        FormationShape::Lattice {
            spacing_m: 900.0,
            count: 50
        }
    );
    assert_eq!(
        parse("formation = { shape = \"rings\", ring_radii_m = [0, 800], counts = [1, 6] }")
            .unwrap(),
        FormationShape::Rings {
            ring_radii_m: vec![0.0, 800.0],
            counts: vec![1, 6],
            rotation_deg: 0.0
        }
    );
    assert_eq!(
        parse("formation = { shape = \"slots\", offsets = [[1, 2], [3.5, -4]] }").unwrap(),
        FormationShape::Slots {
            offsets: vec![[1.0, 2.0], [3.5, -4.0]]
        }
    );
    assert_eq!(
        parse("formation = { shape = \"slots_csv\", path = \"a.csv\" }").unwrap(),
        FormationShape::SlotsCsv {
            path: "a.csv".into()
        }
    );
    assert!(parse("formation = { shape = \"polygon\", sides = 6, radius = 1500 }").is_err());
    assert!(parse("formation = { shape = \"star\" }").is_err());
    let json = serde_json::to_string(&polygon(6, 1500.0, 0.0)).unwrap();
    assert_eq!(
        json,
        r#"{"shape":"polygon","sides":6,"radius_m":1500.0,"rotation_deg":0.0}"#
    );
}

#[test]
fn hexagon_circles_overlap_exactly_when_twice_the_radius_reaches_the_side() {
    let centres = slots_around(
        vec2(1062.0, 1062.0),
        &polygon(6, 1500.0, 0.0).offsets().unwrap(),
    );
    let stable = check_loose_coupling(&centres, &[400.0; 6], None, 1.0);
    assert!(stable.is_stable(), "{stable:?}");
    let report = check_loose_coupling(&centres, &[800.0; 6], None, 1.0);
    let pairs: Vec<(usize, usize)> = report
        .overlapping_pairs
        .iter()
        .map(|p| (p.0, p.1))
        .collect();
    assert_eq!(pairs, vec![(0, 1), (0, 5), (1, 2), (2, 3), (3, 4), (4, 5)]);
    for &(_, _, d) in &report.overlapping_pairs {
        assert!((d - 1500.0).abs() < 1e-9);
    }
    // Touching circles (sum of radii equal to the distance) count as meeting: eq. 2 is strict.
    let touching = check_loose_coupling(&[vec2(0.0, 0.0), vec2(10.0, 0.0)], &[4.0, 6.0], None, 1.0);
    assert_eq!(touching.overlapping_pairs, vec![(0, 1, 10.0)]);
}

#[test]
fn radius_violations_report_signed_deviation() {
    let centres = [vec2(0.0, 0.0), vec2(5000.0, 0.0), vec2(0.0, 5000.0)];
    let radii = [400.0, 400.0, 100.0];
    let positions = [vec2(400.5, 0.0), vec2(5000.0, 397.0), vec2(0.0, 5120.0)];
    let report = check_loose_coupling(&centres, &radii, Some(&positions), 1.0);
    assert_eq!(report.radius_violations.len(), 2);
    assert_eq!(report.radius_violations[0].0, 1);
    assert!((report.radius_violations[0].1 + 3.0).abs() < 1e-9);
    assert_eq!(report.radius_violations[1].0, 2);
    assert!((report.radius_violations[1].1 - 20.0).abs() < 1e-9);
    assert!(report.overlapping_pairs.is_empty());
    let nan = check_loose_coupling(
        &centres[..1],
        &radii[..1],
        Some(&[vec2(f64::NAN, 0.0)]),
        1.0,
    );
    assert_eq!(
        nan.radius_violations.len(),
        1,
        "NaN positions are never on their circle"
    );
}

#[test]
fn grid_overlap_check_equals_all_pairs_oracle_on_random_layouts() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for trial in 0..300 {
        let n = rng.gen_range(0..200);
        let side = rng.gen_range(100.0..20_000.0);
        let centres: Vec<Vec2> = (0..n)
            .map(|_| vec2(rng.gen_range(-side..side), rng.gen_range(-side..side)))
            .collect();
        let max_r = rng.gen_range(0.0..side / 4.0);
        let radii: Vec<f64> = (0..n)
            .map(|_| {
                if rng.gen_bool(0.1) {
                    0.0
                } else {
                    rng.gen_range(0.0..=max_r)
                }
            })
            .collect();
        let report = check_loose_coupling(&centres, &radii, None, 1.0);
        assert_eq!(
            report.overlapping_pairs,
            all_pairs_overlaps(&centres, &radii),
            "trial {trial}"
        );
    }
}

#[test]
fn coincident_points_with_zero_radius_meet() {
    let centres = [vec2(3.0, 3.0), vec2(3.0, 3.0), vec2(4.0, 3.0)];
    let report = check_loose_coupling(&centres, &[0.0; 3], None, 0.5);
    assert_eq!(report.overlapping_pairs, vec![(0, 1, 0.0)]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn overlap_check_matches_oracle(
        circles in prop::collection::vec((-5e3..5e3f64, -5e3..5e3f64, 0.0..800.0f64), 0..60),
    ) {
        let centres: Vec<Vec2> = circles.iter().map(|&(x, y, _)| vec2(x, y)).collect();
        let radii: Vec<f64> = circles.iter().map(|&(_, _, r)| r).collect();
        let report = check_loose_coupling(&centres, &radii, None, 1.0);
        prop_assert_eq!(report.overlapping_pairs, all_pairs_overlaps(&centres, &radii));
    }

    #[test]
    fn polygon_vertices_lie_on_the_circle(sides in 1usize..40, radius in 1.0..1e4f64, rotation in -720.0..720.0f64) {
        let offsets = polygon(sides, radius, rotation).offsets().unwrap();
        prop_assert_eq!(offsets.len(), sides);
        for p in &offsets {
            prop_assert!((p.norm() - radius).abs() < 1e-9 * radius);
        }
        if sides >= 3 {
            prop_assert!((min_pair_distance(&offsets) - 2.0 * radius * (PI / sides as f64).sin()).abs() < 1e-7 * radius);
        }
    }

    #[test]
    fn lattice_spacing_is_the_minimum_distance(count in 2usize..300, spacing in 1.0..5e3f64) {
        let offsets = FormationShape::Lattice { spacing_m: spacing, count }.offsets().unwrap();
        prop_assert_eq!(offsets.len(), count);
        prop_assert!((min_pair_distance(&offsets) - spacing).abs() < 1e-9 * spacing);
    }
}
