//! Formation geometry: the slot offsets of a formation shape (the vertices of the paper's
//! hexagon, or larger layouts for big fleets) and the loose-coupling stability check of eq. 2.
//!
//! Offsets are relative to the formation centre, x east and y north, metres. Pure: a shape read
//! from a CSV file is parsed from text that the caller has read ([`parse_slots_csv`],
//! [`FormationShape::offsets_with_reader`]).
use crate::core::config::{Problem, Problems};
use crate::core::geometry::{vec2, Vec2};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::f64::consts::TAU;

/// Most slots a generated shape may have.
pub const MAX_SLOTS: usize = 1_000_000;

/// The shape of a formation: where its slots are relative to its centre.
///
/// Config form: `formation = { shape = "polygon", sides = 6, radius_m = 1500 }` and so on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum FormationShape {
    /// The vertices of a regular polygon of circumradius `radius_m` (the paper: 6 sides,
    /// 1500 m). Vertex k is at angle `rotation_deg + 360°·k/sides` counter-clockwise from +x, so
    /// with the default rotation 0 the first vertex is on +x.
    Polygon {
        /// Number of vertices (slots), at least 3.
        sides: usize,
        /// Circumradius: each slot's distance from the formation centre, m.
        radius_m: f64,
        /// Angle of the first vertex, degrees counter-clockwise from +x (east).
        #[serde(default)]
        rotation_deg: f64,
    },
    /// An explicit list of `[x, y]` offsets.
    Slots {
        /// Each slot's `[x, y]` offset from the formation centre, m (x east, y north).
        offsets: Vec<[f64; 2]>,
    },
    /// Concentric rings: ring k has `counts[k]` slots evenly spaced on radius `ring_radii_m[k]`,
    /// the first at `rotation_deg` from +x. A ring of radius 0 must have one slot (the centre).
    Rings {
        /// Radius of each ring, m (0 for a slot at the centre).
        ring_radii_m: Vec<f64>,
        /// Slots on each ring, one count per radius.
        counts: Vec<usize>,
        /// Angle of each ring's first slot, degrees counter-clockwise from +x.
        #[serde(default)]
        rotation_deg: f64,
    },
    /// The first `count` points of a hexagonal lattice of pitch `spacing_m` (one lattice axis on
    /// +x, a point on the centre), in order of distance from the centre, ties broken by angle
    /// counter-clockwise from +x in [0°, 360°).
    Lattice {
        /// Distance between neighbouring lattice points, m.
        spacing_m: f64,
        /// Number of slots.
        count: usize,
    },
    /// Offsets read from a CSV file of `x,y` lines (see [`parse_slots_csv`]); the path is
    /// resolved by the caller.
    SlotsCsv {
        /// The CSV file, relative to the scenario file's folder.
        path: String,
    },
}

impl Default for FormationShape {
    /// The paper's hexagon: 6 vertices 1500 m from the centre.
    fn default() -> Self {
        FormationShape::Polygon {
            sides: 6,
            radius_m: 1500.0,
            rotation_deg: 0.0,
        }
    }
}

/// Why a formation's offsets could not be produced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormationError {
    /// A parameter of the shape is out of range; `field` is relative to the formation.
    #[error("formation `{field}` = {value}: {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    /// A line of a slots CSV text is malformed (lines count from 1).
    #[error("slots CSV line {line}: {message}")]
    CsvLine { line: usize, message: String },
    /// The CSV file of a `slots_csv` shape could not be read.
    #[error("slots_csv `{path}`: cannot read the file: {reason}")]
    CsvUnreadable { path: String, reason: String },
    /// `offsets()` was asked for a `slots_csv` shape, whose file this pure module does not read.
    #[error(
        "slots_csv `{path}`: the file is read by the caller: use \
         FormationShape::offsets_with_reader or parse_slots_csv on its text"
    )]
    CsvNotLoaded { path: String },
}

impl FormationShape {
    /// The slot offsets. Fails on invalid parameters, and for [`FormationShape::SlotsCsv`],
    /// whose file must be read by the caller ([`FormationShape::offsets_with_reader`]).
    pub fn offsets(&self) -> Result<Vec<Vec2>, FormationError> {
        self.offsets_with_reader(|path| {
            Err(FormationError::CsvNotLoaded {
                path: path.to_string(),
            })
        })
    }

    /// The slot offsets, calling `read_csv(path)` for the text of a `slots_csv` file (the only
    /// shape that needs outside data).
    pub fn offsets_with_reader(
        &self,
        read_csv: impl FnOnce(&str) -> Result<String, FormationError>,
    ) -> Result<Vec<Vec2>, FormationError> {
        if let Some(problem) = self.problems().into_iter().next() {
            return Err(FormationError::Invalid {
                field: problem.key,
                value: problem.value,
                allowed: problem.allowed,
            });
        }
        Ok(match self {
            FormationShape::Polygon {
                sides,
                radius_m,
                rotation_deg,
            } => ring(*radius_m, *sides, *rotation_deg),
            FormationShape::Slots { offsets } => offsets.iter().map(|&[x, y]| vec2(x, y)).collect(),
            FormationShape::Rings {
                ring_radii_m,
                counts,
                rotation_deg,
            } => ring_radii_m
                .iter()
                .zip(counts)
                .flat_map(|(&r, &n)| ring(r, n, *rotation_deg))
                .collect(),
            FormationShape::Lattice { spacing_m, count } => hex_lattice(*spacing_m, *count),
            FormationShape::SlotsCsv { path } => parse_slots_csv(&read_csv(path)?)?,
        })
    }

    /// Pushes one problem per bad parameter, keyed `{key}.field`.
    pub fn check(&self, key: &str, problems: &mut Problems) {
        for mut problem in self.problems() {
            problem.key = format!("{key}.{}", problem.key);
            problems.push(problem);
        }
    }

    /// The number of slots, when it is known without reading a file.
    pub fn slot_count(&self) -> Option<usize> {
        match self {
            FormationShape::Polygon { sides, .. } => Some(*sides),
            FormationShape::Slots { offsets } => Some(offsets.len()),
            FormationShape::Rings { counts, .. } => Some(counts.iter().sum()),
            FormationShape::Lattice { count, .. } => Some(*count),
            FormationShape::SlotsCsv { .. } => None,
        }
    }

    /// Problems with keys relative to the shape.
    fn problems(&self) -> Vec<Problem> {
        let mut p = Problems::default();
        match self {
            FormationShape::Polygon {
                sides,
                radius_m,
                rotation_deg,
            } => {
                if *sides == 0 {
                    p.push(Problem::error("sides", sides, "must be at least 1"));
                }
                p.positive("radius_m", *radius_m);
                p.finite("rotation_deg", *rotation_deg);
            }
            FormationShape::Slots { offsets } => {
                if offsets.is_empty() {
                    p.push(Problem::error(
                        "offsets",
                        "[]",
                        "needs at least one [x, y] offset",
                    ));
                }
                for (i, [x, y]) in offsets.iter().enumerate() {
                    if !(x.is_finite() && y.is_finite()) {
                        p.push(Problem::error(
                            format!("offsets[{i}]"),
                            format!("[{x}, {y}]"),
                            "both coordinates must be finite numbers",
                        ));
                    }
                }
            }
            FormationShape::Rings {
                ring_radii_m,
                counts,
                rotation_deg,
            } => {
                if ring_radii_m.is_empty() {
                    p.push(Problem::error(
                        "ring_radii_m",
                        "[]",
                        "needs at least one ring",
                    ));
                }
                if ring_radii_m.len() != counts.len() {
                    p.push(Problem::error(
                        "counts",
                        format!("{} entries", counts.len()),
                        format!(
                            "must have one count per ring: ring_radii_m has {} entries",
                            ring_radii_m.len()
                        ),
                    ));
                }
                for (i, (&r, &n)) in ring_radii_m.iter().zip(counts).enumerate() {
                    p.non_negative(&format!("ring_radii_m[{i}]"), r);
                    if n == 0 {
                        p.push(Problem::error(
                            format!("counts[{i}]"),
                            n,
                            "must be at least 1",
                        ));
                    } else if r == 0.0 && n != 1 {
                        p.push(Problem::error(
                            format!("counts[{i}]"),
                            n,
                            "a ring of radius 0 is the centre and holds exactly 1 slot",
                        ));
                    }
                }
                p.finite("rotation_deg", *rotation_deg);
            }
            FormationShape::Lattice { spacing_m, count } => {
                p.positive("spacing_m", *spacing_m);
                if *count == 0 {
                    p.push(Problem::error("count", count, "must be at least 1"));
                }
            }
            FormationShape::SlotsCsv { path } => {
                if path.trim().is_empty() {
                    p.push(Problem::error(
                        "path",
                        "\"\"",
                        "must name a CSV file of x,y lines",
                    ));
                }
            }
        }
        // Guard the allocation: a typo such as count = 1e9 must be an error, not an abort.
        let generated = match self {
            FormationShape::Polygon { sides, .. } => Some(("sides", *sides)),
            FormationShape::Lattice { count, .. } => Some(("count", *count)),
            FormationShape::Rings { counts, .. } => Some((
                "counts",
                counts.iter().fold(0usize, |a, &c| a.saturating_add(c)),
            )),
            _ => None,
        };
        if let Some((field, slots)) = generated {
            if slots > MAX_SLOTS {
                p.push(Problem::error(
                    field,
                    format!("{slots} slots"),
                    format!("at most {MAX_SLOTS} slots"),
                ));
            }
        }
        p.0
    }
}

/// `count` points evenly spaced on a circle of `radius`, the first at `rotation_deg` from +x.
fn ring(radius: f64, count: usize, rotation_deg: f64) -> Vec<Vec2> {
    let rotation = rotation_deg.to_radians();
    (0..count)
        .map(|k| {
            let (s, c) = (rotation + TAU * k as f64 / count as f64).sin_cos();
            vec2(radius * c, radius * s)
        })
        .collect()
}

/// The first `count` points of the hexagonal lattice {spacing·(i + j/2, j·√3/2)} by distance
/// from the origin, then by angle in [0, 2π).
fn hex_lattice(spacing: f64, count: usize) -> Vec<Vec2> {
    // |i·a + j·b|² / spacing² = i² + ij + j² is an integer, so distance ties are exact.
    let norm = |i: i64, j: i64| i * i + i * j + j * j;
    let angle = |i: i64, j: i64| {
        let a = (j as f64 * 3f64.sqrt() / 2.0).atan2(i as f64 + j as f64 / 2.0);
        if a < 0.0 {
            a + TAU
        } else {
            a
        }
    };
    // About 3.63·ρ² lattice points lie within ρ pitches; the square |i|, |j| ≤ k of lattice
    // indices contains the whole disc of radius k·√3/2 pitches.
    let mut reach = ((count as f64 / 3.0).sqrt() * 2.0 / 3f64.sqrt()).ceil() as i64 + 2;
    loop {
        // Keep only the disc that the index square fully contains, so no nearer point is missed.
        let disc = 3 * reach * reach / 4;
        let mut points: Vec<(i64, i64)> = Vec::new();
        for i in -reach..=reach {
            for j in -reach..=reach {
                if norm(i, j) <= disc {
                    points.push((i, j));
                }
            }
        }
        if points.len() >= count {
            points.sort_by(|&(i1, j1), &(i2, j2)| {
                norm(i1, j1)
                    .cmp(&norm(i2, j2))
                    .then(angle(i1, j1).total_cmp(&angle(i2, j2)))
            });
            return points[..count]
                .iter()
                .map(|&(i, j)| {
                    vec2(
                        spacing * (i as f64 + j as f64 / 2.0),
                        spacing * j as f64 * 3f64.sqrt() / 2.0,
                    )
                })
                .collect();
        }
        reach *= 2;
    }
}

/// Parses slot offsets from CSV text: one `x,y` pair (metres) per line; blank lines and lines
/// starting with `#` are skipped, and a first line whose fields are not numbers (such as
/// `x_m,y_m`) is taken as a header. Errors name the line (counting from 1).
pub fn parse_slots_csv(text: &str) -> Result<Vec<Vec2>, FormationError> {
    let mut offsets = Vec::new();
    let mut seen_content = false;
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        let first_content = !seen_content;
        seen_content = true;
        if fields.len() != 2 {
            return Err(FormationError::CsvLine {
                line,
                message: format!(
                    "expected 2 fields `x,y`, found {} in `{trimmed}`",
                    fields.len()
                ),
            });
        }
        let parsed: Vec<Result<f64, _>> = fields.iter().map(|f| f.parse::<f64>()).collect();
        if first_content && parsed.iter().all(|v| v.is_err()) {
            continue; // header
        }
        let mut xy = [0.0; 2];
        for (k, (value, field)) in parsed.into_iter().zip(&fields).enumerate() {
            let name = ["x", "y"][k];
            match value {
                Ok(v) if v.is_finite() => xy[k] = v,
                _ => {
                    return Err(FormationError::CsvLine {
                        line,
                        message: format!("{name} = `{field}` is not a finite number"),
                    })
                }
            }
        }
        offsets.push(vec2(xy[0], xy[1]));
    }
    if offsets.is_empty() {
        return Err(FormationError::CsvLine {
            line: text.lines().count().max(1),
            message: "no `x,y` slot lines found; the file needs at least one slot".to_string(),
        });
    }
    Ok(offsets)
}

/// Absolute slot positions: `centre + offset` for each offset.
pub fn slots_around(centre: Vec2, offsets: &[Vec2]) -> Vec<Vec2> {
    offsets.iter().map(|o| centre + o).collect()
}

/// The outcome of the eq. 2 stability check.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LooseCouplingReport {
    /// (vehicle index, d − R_i) for each vehicle whose distance d from its centre differs from
    /// its radius by more than ε; positive means outside the circle. Sorted by index.
    pub radius_violations: Vec<(usize, f64)>,
    /// (i, j, ‖l_i − l_j‖) with i < j for each pair of circles that touch or overlap
    /// (‖l_i − l_j‖ ≤ R_i + R_j). Sorted by (i, j).
    pub overlapping_pairs: Vec<(usize, usize, f64)>,
}

impl LooseCouplingReport {
    /// Eq. 2 holds: every vehicle is on its circle within ε and no two circles meet.
    pub fn is_stable(&self) -> bool {
        self.radius_violations.is_empty() && self.overlapping_pairs.is_empty()
    }
}

/// Checks eq. 2 for circles of `radii` around `centres` and, when given, vehicles at
/// `positions` (vehicle i belongs to circle i). Entries beyond the shortest of the slices are
/// ignored. Overlaps are found with a uniform grid of cell 2·max radius, so the cost is linear
/// in the number of circles plus the number of close pairs.
pub fn check_loose_coupling(
    centres: &[Vec2],
    radii: &[f64],
    positions: Option<&[Vec2]>,
    epsilon_m: f64,
) -> LooseCouplingReport {
    let n = centres.len().min(radii.len());
    let mut report = LooseCouplingReport::default();
    if let Some(positions) = positions {
        for (i, p) in positions.iter().enumerate().take(n) {
            let deviation = (p - centres[i]).norm() - radii[i];
            // A NaN deviation (or ε) must be reported, not silently accepted.
            if deviation.abs() > epsilon_m || deviation.is_nan() || epsilon_m.is_nan() {
                report.radius_violations.push((i, deviation));
            }
        }
    }
    let max_radius = radii[..n].iter().copied().fold(0.0_f64, f64::max);
    // Circles meet only if their centres are within 2·max radius, i.e. in neighbouring cells.
    let cell = if max_radius > 0.0 && max_radius.is_finite() {
        2.0 * max_radius
    } else {
        1.0
    };
    let key = |p: &Vec2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, c) in centres.iter().enumerate().take(n) {
        grid.entry(key(c)).or_default().push(i);
    }
    for (i, c) in centres.iter().enumerate().take(n) {
        let (kx, ky) = key(c);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let Some(members) = grid.get(&(kx.saturating_add(dx), ky.saturating_add(dy)))
                else {
                    continue;
                };
                for &j in members {
                    if j > i {
                        let distance = (c - centres[j]).norm();
                        if distance <= radii[i] + radii[j] {
                            report.overlapping_pairs.push((i, j, distance));
                        }
                    }
                }
            }
        }
    }
    if max_radius.is_infinite() {
        // An infinite circle meets every other one, whatever cell it landed in.
        report.overlapping_pairs = all_pairs_overlaps(&centres[..n], &radii[..n]);
    }
    report
        .overlapping_pairs
        .sort_unstable_by_key(|&(i, j, _)| (i, j));
    report
}

/// All-pairs O(N²) overlap oracle for [`check_loose_coupling`] (tests and tiny fleets).
pub fn all_pairs_overlaps(centres: &[Vec2], radii: &[f64]) -> Vec<(usize, usize, f64)> {
    let n = centres.len().min(radii.len());
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let distance = (centres[i] - centres[j]).norm();
            if distance <= radii[i] + radii[j] {
                pairs.push((i, j, distance));
            }
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_papers_hexagon() {
        let offsets = FormationShape::default().offsets().unwrap();
        assert_eq!(offsets.len(), 6);
        assert!((offsets[0] - vec2(1500.0, 0.0)).norm() < 1e-9);
        assert!((offsets[1] - vec2(750.0, 1500.0 * 3f64.sqrt() / 2.0)).norm() < 1e-9);
    }

    #[test]
    fn check_prefixes_keys() {
        let shape = FormationShape::Rings {
            ring_radii_m: vec![0.0, -5.0],
            counts: vec![2, 3],
            rotation_deg: 0.0,
        };
        let mut problems = Problems::default();
        shape.check("mission.formation", &mut problems);
        let keys: Vec<&str> = problems.0.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            vec![
                "mission.formation.counts[0]",
                "mission.formation.ring_radii_m[1]"
            ]
        );
    }
}
