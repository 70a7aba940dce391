//! Capture in, restored capture out: localisation, lattice indexing and restoration in
//! one call.

use imaging::{ColorImage, Image};
use ndarray::{ArrayView2, ArrayView3};

use crate::cellfit::Footprint;
use crate::error::{Error, Result};
use crate::lattice::{Lattice, LatticeConfig, index_lattice};
use crate::locate::{Localisation, LocateConfig, locate};
use crate::restore::{RestoreConfig, Restored, restore, restore_color};

/// Parameters of [`restore_capture`]: one config per stage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ProcamConfig {
    /// Localisation of the projected pixels (section 5.3.1).
    pub locate: LocateConfig,
    /// Lattice indexing (section 5.4).
    pub lattice: LatticeConfig,
    /// Depixelation and virtualisation (sections 5.4.1–5.4.2).
    pub restore: RestoreConfig,
}

/// The restored capture and what was found on the way.
#[derive(Debug, Clone)]
pub struct Restoration<I> {
    /// The restored image (same size and channels as the capture).
    pub image: I,
    /// The indexed centre-high-pixels.
    pub lattice: Lattice,
    /// The high-pixel map, block line sets and normalised image.
    pub localisation: Localisation,
    /// The fitted footprint of a projected pixel (`None` with centre-window values).
    pub footprint: Option<Footprint>,
    /// The fitted ambient light per channel (empty with centre-window values).
    pub ambient: Vec<f64>,
}

impl<I> Restoration<I> {
    fn new(restored: Restored<I>, lattice: Lattice, localisation: Localisation) -> Self {
        Self {
            image: restored.image,
            lattice,
            localisation,
            footprint: restored.footprint,
            ambient: restored.ambient,
        }
    }
}

/// Locates, indexes and restores a grey capture (0..255 scale). Errors: those of
/// [`locate`], [`index_lattice`] and [`restore`].
pub fn restore_capture(captured: ArrayView2<'_, f32>, config: &ProcamConfig) -> Result<Restoration<Image>> {
    let localisation = locate(captured, &config.locate)?;
    let lattice = index_lattice(&localisation, &config.lattice)?;
    let restored = restore(captured, localisation.high.view(), &lattice, &config.restore)?;
    Ok(Restoration::new(restored, lattice, localisation))
}

/// [`restore_capture`] for a colour capture `[y, x, channel]`: the projected pixels are
/// located on the luma (`imaging::image::to_grey`: BT.601; grey + alpha read as grey)
/// and every channel is restored through the same lattice.
pub fn restore_capture_color(
    captured: ArrayView3<'_, f32>,
    config: &ProcamConfig,
) -> Result<Restoration<ColorImage>> {
    let (h, w, c) = captured.dim();
    if h == 0 || w == 0 || c == 0 {
        return Err(Error::Empty {
            what: "captured image",
        });
    }
    let grey = imaging::image::to_grey(captured)?;
    let localisation = locate(grey.view(), &config.locate)?;
    let lattice = index_lattice(&localisation, &config.lattice)?;
    let restored = restore_color(captured, localisation.high.view(), &lattice, &config.restore)?;
    Ok(Restoration::new(restored, lattice, localisation))
}
