//! Fitting bodies and rigid objects to markers and joint targets (thesis §2.4, Table 2.1).
pub mod layout;
pub mod rigid;
