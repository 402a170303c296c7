//! What a sweep reports: the metrics named by `[sweep] metrics` or `--metric`, read from
//! each point's output tables ([`metric`]), laid out as one table across points
//! ([`table`]), drawn against a swept parameter as one panel per fraction ([`plot`]),
//! summarised as how far each parameter moves each metric ([`sensitivity`]), with axis
//! titles in words ([`labels`]), and put on one page ([`report`]). The sweep itself
//! (points, the merged graph, scheduling) is the engine's; this is the part that reads
//! tables.

pub mod labels;
pub(crate) mod metric;
pub mod plot;
pub mod report;
pub mod results;
pub mod sensitivity;
pub(crate) mod table;

pub use metric::{Aggregate, Metric, MetricValues, NamedTable};
pub use results::{Dimension, SweepResults};
pub use table::{PointRow, sweep_table};
