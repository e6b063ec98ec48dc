//! Evaluation: Panoptic-DeepLab post-processing, PQ, PDC-Q and depth metrics, the per-horizon
//! evaluator shared by `eval`, `score` and validation, the PNG-folder scorer and the reports.
//! Decisions are documented in docs/metrics.md.
pub mod column;
pub mod depth;
pub mod evaluate;
pub mod forecast;
pub mod native;
pub mod pdcq;
pub mod postprocess;
pub mod pq;
pub mod report;
pub mod score;

pub use column::{Column, EvalSample};
pub use depth::{DepthAccumulator, DepthConfig, DepthErrors};
pub use evaluate::{evaluate, EvalOptions, EvalOutcome};
pub use forecast::{ForecastMetrics, ForecastReport, HorizonReport, MetricsConfig};
pub use pdcq::{PdcqAccumulator, PDCQ_THRESHOLDS};
pub use postprocess::{panoptic_fusion, PanopticPrediction};
pub use pq::{PqResult, PqStats};
pub use score::{score_dirs, ScoreOptions};
