//! # zoomlens-calib — zoom-lens calibration (thesis section 4.4)
//!
//! Not yet implemented. This crate will hold the calibration of a zoom lens from
//! checkerboard captures at several zoom settings (magnification and principal-point
//! drift as functions of the zoom setting, registered with `register`) and the
//! planning of the right zoom setting for a requested magnification.
