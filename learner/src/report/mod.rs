//! Reports: the figures and tables of a run (and of a sweep, when there is one), as a
//! self-contained `report.html` with SVG figures, PNG copies and a `summary.json`.

/// The data contract between `run`/`sweep` and the report (serde types).
pub mod data;
