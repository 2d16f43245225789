//! Integration tests, one binary: each module covers one piece of the engine.

mod simsync;
