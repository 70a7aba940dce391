//! # procam — projector-camera artifact removal (thesis chapter 5)
//!
//! Not yet implemented. This crate will hold the re-formation model of a projected
//! and captured image (eq 5.1), the localisation of projected pixels ("high-pixels")
//! from local phase and frequency (section 5.3, on `localphase`), depixelation and
//! defocus restoration (section 5.4), and high-resolution projector virtualisation.
