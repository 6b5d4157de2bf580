//! Spatial queries, GRAB contact annotation (thesis §2.4.5, App. A.2) and interaction metrics.
pub mod spatial;
pub mod metrics;
pub mod annotate;
pub mod take;
