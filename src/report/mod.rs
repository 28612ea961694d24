//! The run report: the paper's figures as SVG and one self-contained `report.html` per run
//! directory, plus a comparison page for `uavbs compare`.
//!
//! Layout: [`data`] reads the run directory into a [`RunData`] (streaming; large fleets are
//! sampled), [`analysis`] computes from it what the figures show beyond the telemetry (pure),
//! [`figures`] turns a `RunData` into SVG strings (pure), [`html`] turns it into the page
//! (pure). [`render_run`] and [`render_comparison`] are the only functions that touch files.

pub mod analysis;
pub mod data;
pub mod figures;
pub mod foxglove;
pub mod geojson;
pub mod html;
pub mod series;

use std::path::{Path, PathBuf};

pub use data::{RunData, Sample, Stage, Summary, VehicleTrack, MAX_PLOTTED_VEHICLES};
pub use figures::{render_figures, Figure};

/// Everything that can go wrong while reading a run directory or writing its report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// `summary.json` is not JSON or a field has the wrong shape.
    #[error("{path}: field `{field}`: {message} (the run-directory contract: README.md, section \"The run directory\")")]
    Summary {
        /// The file.
        path: PathBuf,
        /// Top-level field that failed.
        field: String,
        /// What serde said.
        message: String,
    },
    /// `telemetry.csv` is not well-formed CSV.
    #[error("{path}: line {line}: {message}")]
    Telemetry {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What the CSV reader said.
        message: String,
    },
    /// `telemetry.csv` lacks contract columns.
    #[error("{path}: missing columns {columns}; the header must contain {}", data::TELEMETRY_COLUMNS.join(","))]
    MissingColumns {
        /// The file.
        path: PathBuf,
        /// Comma-separated missing names.
        columns: String,
    },
    /// A telemetry cell does not parse.
    #[error("{path}: line {line}, column `{column}`: {value:?} is not {expected}")]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// Column name.
        column: String,
        /// The cell.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// Plotters failed to draw a figure.
    #[error("figure {figure}: {message}")]
    Plot {
        /// File name of the figure.
        figure: &'static str,
        /// Plotters' message.
        message: String,
    },
    /// The run cannot be exported as asked (no geodetic origin, a config that no longer
    /// compiles); the message names the file and the fix.
    #[error("{0}")]
    Export(String),
    /// A caller-supplied argument is unusable.
    #[error("{what}: {value:?} {problem}")]
    BadArgument {
        /// Which argument.
        what: &'static str,
        /// Its value.
        value: String,
        /// What is wrong and what is allowed.
        problem: String,
    },
}

/// The files a report run wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOutput {
    /// The page.
    pub report_html: PathBuf,
    /// Every SVG written, in report order.
    pub figures: Vec<PathBuf>,
}

/// Reads `summary.json` and `telemetry.csv` from `run_dir` and writes every figure and
/// `report.html` into it.
pub fn render_run(run_dir: &Path) -> Result<ReportOutput, ReportError> {
    let data = RunData::load(run_dir)?;
    let figures = render_figures(&data)?;
    let run_name = run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| run_dir.display().to_string());
    let page = html::report_html(&data, &figures, &run_name);
    let mut written = Vec::with_capacity(figures.len());
    for f in &figures {
        written.push(write_file(&run_dir.join(&f.file_name), &f.svg)?);
    }
    let report_html = write_file(&run_dir.join("report.html"), &page)?;
    Ok(ReportOutput {
        report_html,
        figures: written,
    })
}

/// Writes `comparison.html` (a table of `columns` × `rows` and the `figures`, given as
/// `(file name, svg)`) into `out_dir`, creating it; returns the page's path.
pub fn render_comparison(
    out_dir: &Path,
    title: &str,
    columns: &[&str],
    rows: &[Vec<String>],
    figures: &[(String, String)],
) -> Result<PathBuf, ReportError> {
    for (i, row) in rows.iter().enumerate() {
        if row.len() != columns.len() {
            return Err(ReportError::BadArgument {
                what: "rows",
                value: format!("row {i} with {} cells", row.len()),
                problem: format!("must have one cell per column ({})", columns.len()),
            });
        }
    }
    for (name, _) in figures {
        let plain = !name.is_empty()
            && !name.contains(['/', '\\'])
            && name != ".."
            && !name.starts_with('.')
            && name.ends_with(".svg");
        if !plain {
            return Err(ReportError::BadArgument {
                what: "figures",
                value: name.clone(),
                problem: "must be a plain file name ending in .svg (no directories, not hidden)"
                    .into(),
            });
        }
    }
    std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    for (name, svg) in figures {
        write_file(&out_dir.join(name), svg)?;
    }
    write_file(
        &out_dir.join("comparison.html"),
        &html::comparison_html(title, columns, rows, figures),
    )
}

fn write_file(path: &Path, contents: &str) -> Result<PathBuf, ReportError> {
    std::fs::write(path, contents).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(path.to_path_buf())
}
