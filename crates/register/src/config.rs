//! Method selection and the top-level configuration of [`crate::register`].

use imaging::geometry::Model;

use crate::error::{Error, Result};
use crate::fmt::FmtConfig;
use crate::gd::GdConfig;
use crate::local_phase::PhaseConfig;
use crate::phasecorr::PhaseCorrConfig;
use crate::ransac::RansacConfig;

/// The registration method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Method {
    /// Local-phase registration, Algorithm 1 of the thesis (all models). The default.
    #[default]
    Phase,
    /// Intensity minimisation: inverse-compositional Gauss–Newton on SSD (all models).
    Gd,
    /// Corner features, descriptor matching and RANSAC (all models).
    Ransac,
    /// Fourier–Mellin transform (translation and similarity only).
    Fmt,
    /// Sub-pixel phase correlation (translation only).
    PhaseCorr,
}

impl Method {
    /// All methods, in CLI order.
    pub const ALL: [Method; 5] = [
        Method::Phase,
        Method::Gd,
        Method::Ransac,
        Method::Fmt,
        Method::PhaseCorr,
    ];

    /// The lower-case name used by the CLI and JSON (`"phase"`, `"gd"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Method::Phase => "phase",
            Method::Gd => "gd",
            Method::Ransac => "ransac",
            Method::Fmt => "fmt",
            Method::PhaseCorr => "phasecorr",
        }
    }

    /// Whether the method can estimate `model`.
    pub fn supports(self, model: Model) -> bool {
        match self {
            Method::Phase | Method::Gd | Method::Ransac => true,
            Method::Fmt => model <= Model::Similarity,
            Method::PhaseCorr => model == Model::Translation,
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "phase" | "localphase" | "local-phase" => Ok(Method::Phase),
            "gd" => Ok(Method::Gd),
            "ransac" => Ok(Method::Ransac),
            "fmt" | "fourier-mellin" => Ok(Method::Fmt),
            "phasecorr" | "phase-correlation" => Ok(Method::PhaseCorr),
            other => Err(format!(
                "unknown method '{other}' (expected phase, gd, ransac, fmt or phasecorr)"
            )),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Configuration of [`crate::register`]: the method, the model and each method's
/// parameters (only the selected method's block is used).
///
/// `Config::default()` is local-phase registration of an affine model with the
/// defaults documented on each block.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Registration method (default [`Method::Phase`]).
    pub method: Method,
    /// Transform class to estimate (default [`Model::Affine`]).
    pub model: Model,
    /// Return `Ok` with `converged = false` instead of an error when an iterative
    /// method reaches its iteration limit (default `false`: non-convergence is an
    /// [`Error::NotConverged`]).
    pub allow_unconverged: bool,
    /// Starting estimate for the iterative methods (phase, GD). `None` (default): the
    /// phase method initialises itself (see [`PhaseConfig::init`]), GD starts from the
    /// identity.
    pub initial: Option<imaging::geometry::Transform>,
    /// Local-phase parameters ([`Method::Phase`]).
    pub phase: PhaseConfig,
    /// Gauss–Newton / Lucas–Kanade parameters ([`Method::Gd`]).
    pub gd: GdConfig,
    /// Feature + RANSAC parameters ([`Method::Ransac`]).
    pub ransac: RansacConfig,
    /// Fourier–Mellin parameters ([`Method::Fmt`], and the phase method's similarity
    /// initialisation).
    pub fmt: FmtConfig,
    /// Phase-correlation parameters ([`Method::PhaseCorr`], and the phase method's
    /// translation initialisation).
    pub phasecorr: PhaseCorrConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            method: Method::default(),
            model: Model::Affine,
            allow_unconverged: false,
            initial: None,
            phase: PhaseConfig::default(),
            gd: GdConfig::default(),
            ransac: RansacConfig::default(),
            fmt: FmtConfig::default(),
            phasecorr: PhaseCorrConfig::default(),
        }
    }
}

impl Config {
    /// A default configuration for `method` and `model`.
    pub fn new(method: Method, model: Model) -> Self {
        Self {
            method,
            model,
            ..Self::default()
        }
    }

    /// Checks the selected method's parameters and that it supports the model.
    pub fn validate(&self) -> Result<()> {
        if !self.method.supports(self.model) {
            return Err(Error::UnsupportedModel {
                method: self.method.name(),
                model: self.model,
            });
        }
        match self.method {
            Method::Phase => {
                self.phase.validate()?;
                self.phasecorr.validate()?;
                self.fmt.validate()
            }
            Method::Gd => self.gd.validate(),
            Method::Ransac => self.ransac.validate(),
            Method::Fmt => self.fmt.validate(),
            Method::PhaseCorr => self.phasecorr.validate(),
        }
    }
}

/// The result of a registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// The estimated transform, `x_mov = H x_ref` (DESIGN.md), of the requested model.
    pub transform: imaging::geometry::Transform,
    /// Iterations used (summed over pyramid levels; RANSAC: hypotheses drawn;
    /// phase correlation / FMT: estimation passes).
    pub iterations: usize,
    /// Whether the stopping criterion was met.
    pub converged: bool,
    /// Final residual, method-specific: local phase — weighted RMS of the local
    /// displacement residuals (pixels); GD — RMS intensity difference (0..255 scale);
    /// RANSAC — RMS reprojection error of the inliers (pixels); phase correlation and
    /// FMT — `1 - peak height` of the final correlation.
    pub residual: f64,
    /// Pixels (local phase, GD) or inlier correspondences (RANSAC) in the final fit;
    /// all pixels for phase correlation / FMT.
    pub pixels_used: usize,
}
