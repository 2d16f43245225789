//! Poses: SIM-Sync.

mod simsync;
