//! Structure from motion: loop linking by guided matching.

mod link;
