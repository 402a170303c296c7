//! What a sweep reports: the metrics named by `[sweep] metrics` or `--metric`, read from
//! each point's output tables ([`metric`]), laid out as one table across points
//! ([`table`]) and drawn against a swept parameter ([`plot`]). The sweep itself (points,
//! the merged graph, scheduling) is the engine's; this is the part that reads tables.

pub mod metric;
pub mod plot;
pub mod table;

pub use metric::{Aggregate, Metric, MetricValues, NamedTable};
pub use table::{PointRow, sweep_table};
