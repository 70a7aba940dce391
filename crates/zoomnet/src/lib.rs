//! # zoomnet — optimal-zoom prediction (thesis chapter 4)
//!
//! Not yet implemented. This crate will hold the prediction of the right zoom for a
//! region: the resolution front and rear, training data from image pairs at known
//! zooms, the patch model (eq 4.8), the randomness measure (eq 4.10), the MAP-MRF
//! formulation (eq 4.7) solved with `mrf-bp`, zoom constraints and capture planning.
