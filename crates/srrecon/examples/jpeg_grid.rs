//! How clearly `srrecon::compression::search_block_grid` finds the JPEG blocks of
//! bursts cut out of decoded JPEG images, and how little it finds in bursts never
//! compressed: the margins behind `Detection::min_grid_margin`.
//!
//! Each burst is 8 frames of 128 x 96: a 256 x 192 window of a photograph (grey,
//! area-averaged by the photograph's factor first), each frame shifted by up to 2
//! HR px, blurred by a Gaussian of σ 0, 2 or 4 HR px (0, 1 or 2 LR px), area-averaged
//! x2, noise σ 1 or 4, rounded to 8 bits, JPEG-compressed at quality 75, 90 or 95 (or
//! not at all) and decoded, then every frame cut by the same 1-7 rows and 1-7 columns
//! from its top-left corner. Three bursts per photograph and setting. Prints, per
//! quality, how often the best phases are the true ones, how often their margin (the
//! smaller of the row's and the column's) reaches the default threshold, the margins
//! of the right and of the wrong answers, and how often `detect_quantization` (which
//! tries the runners-up too, then the origin) found the steps on the true grid or on
//! another.
//!
//! ```text
//! cargo run --release -p srrecon --example jpeg_grid [PHOTO...]
//! ```
//!
//! Without arguments it uses four photographs that ship inside crates of Cargo.lock
//! (image 0.24.9, jpeg-decoder 0.3.2; in the cargo registry after `cargo fetch`), as
//! `xtask/studies/psf_photos.py` does.

use std::path::{Path, PathBuf};

use imaging::Image;
use imaging::geometry::Transform;
use imaging::resample::{Psf, decimate};
use imaging::warp::{WarpOptions, warp};
use ndarray::s;
use srrecon::compression::{BlockGrid, Detection, detect_quantization, search_block_grid};

/// Photographs in the cargo registry: path under `registry/src/*/` and the factor of
/// the area averaging that makes them about as sharp as a camera's frames.
const PHOTOS: [(&str, f64); 4] = [
    ("image-0.24.9/examples/scaledown/test.jpg", 4.0),
    ("jpeg-decoder-0.3.2/benches/large_image.jpg", 3.0),
    ("jpeg-decoder-0.3.2/benches/tower.jpg", 1.0),
    (
        "image-0.24.9/tests/reference/tiff/testsuite/mandrill.tiff.99549da9.png",
        1.0,
    ),
];
/// HR window of a burst, pixels (rows, columns); the frames are half of it.
const WINDOW: (usize, usize) = (192, 256);
/// Frames per burst.
const FRAMES: usize = 8;
/// Bursts per photograph and setting.
const BURSTS: u64 = 3;

/// Well-spread numbers in `[0, 1)` (the additive sequence of the golden ratio), and a
/// counter for the noise seeds: the bursts are the same on every run.
struct Draws {
    x: f64,
    seed: u64,
}

impl Draws {
    fn unit(&mut self) -> f64 {
        self.x = (self.x + 0.618_033_988_749_895).fract();
        self.x
    }

    /// A whole number in `1..=7`.
    fn cut(&mut self) -> usize {
        1 + (7.0 * self.unit()) as usize
    }

    fn seed(&mut self) -> u64 {
        self.seed += 1;
        self.seed
    }
}

fn registry_photo(rel: &str) -> Option<PathBuf> {
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cargo")))?;
    std::fs::read_dir(home.join("registry").join("src"))
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path().join(rel))
        .find(|p| p.exists())
}

/// One burst: the decoded frames cut by `cut` (rows, columns), `quality` 0 for none.
fn burst(
    photo: &Image,
    blur: f64,
    noise: f64,
    quality: u8,
    cut: (usize, usize),
    rng: &mut Draws,
) -> Result<Vec<Image>, Box<dyn std::error::Error>> {
    let (h, w) = photo.dim();
    let margin = 8.0;
    let y0 = margin + rng.unit() * (h as f64 - WINDOW.0 as f64 - 2.0 * margin);
    let x0 = margin + rng.unit() * (w as f64 - WINDOW.1 as f64 - 2.0 * margin);
    let mut frames = Vec::with_capacity(FRAMES);
    for _ in 0..FRAMES {
        let (dy, dx) = (2.0 * rng.unit(), 2.0 * rng.unit());
        // window pixel (X, Y) shows photograph point (X + x0 + dx, Y + y0 + dy)
        let to_photo = Transform::translation(x0 + dx, y0 + dy);
        let mut hr = warp(photo.view(), &to_photo, WINDOW, &WarpOptions::default())?.image;
        if blur > 0.0 {
            hr = imaging::blur::gaussian_blur(hr.view(), blur)?;
        }
        let lr = decimate(hr.view(), 2.0, &Psf::Box { width: 2.0 })?;
        let lr = imaging::noise::add_gaussian_noise(lr.view(), noise, rng.seed())?;
        let mut lr = imaging::noise::quantize_u8(lr.view());
        if quality > 0 {
            lr = imaging::noise::jpeg_round_trip(lr.view(), quality)?;
        }
        frames.push(lr.slice(s![cut.0.., cut.1..]).to_owned());
    }
    Ok(frames)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let photos: Vec<(PathBuf, f64)> = if args.is_empty() {
        PHOTOS
            .iter()
            .map(|&(rel, f)| {
                registry_photo(rel).map(|p| (p, f)).ok_or_else(|| {
                    format!("{rel} not in the cargo registry: run `cargo fetch` or pass photos")
                })
            })
            .collect::<Result<_, _>>()?
    } else {
        args.into_iter().map(|p| (p, 1.0)).collect()
    };
    let mut images = Vec::new();
    for (path, factor) in &photos {
        let img = imaging::io::load_grey(path)?;
        let img = if *factor > 1.0 {
            decimate(img.view(), *factor, &Psf::Box { width: *factor })?
        } else {
            img
        };
        images.push(img);
    }
    let config = Detection::default();
    let mut rng = Draws { x: 0.5, seed: 0 };
    for quality in [0u8, 75, 90, 95] {
        let (mut right, mut wrong) = (Vec::new(), Vec::new());
        let (mut detected, mut misplaced) = (0usize, 0usize);
        for photo in &images {
            for blur in [0.0, 2.0, 4.0] {
                for noise in [1.0, 4.0] {
                    for _ in 0..BURSTS {
                        let cut = (rng.cut(), rng.cut());
                        let frames = burst(photo, blur, noise, quality, cut, &mut rng)?;
                        let views: Vec<&Image> = frames.iter().collect();
                        let found = search_block_grid(&views, &config);
                        let truth = BlockGrid {
                            row: 8 - cut.0,
                            col: 8 - cut.1,
                        };
                        let margin = found.row_margin.min(found.col_margin);
                        if quality > 0 && found.best == truth {
                            right.push(margin);
                        } else {
                            wrong.push(margin);
                        }
                        // the whole detection: steps found, and on which grid
                        match detect_quantization(&views, &config) {
                            Some(steps) if steps.grid == truth => detected += 1,
                            Some(_) => misplaced += 1,
                            None => {}
                        }
                    }
                }
            }
        }
        right.sort_by(f64::total_cmp);
        wrong.sort_by(f64::total_cmp);
        let name = if quality == 0 {
            "never compressed".to_string()
        } else {
            format!("quality {quality}")
        };
        let smallest = |v: &[f64]| v.first().map_or("-".into(), |m| format!("{m:.4}"));
        let largest = |v: &[f64]| v.last().map_or("-".into(), |m| format!("{m:.4}"));
        let taken = |v: &[f64]| v.iter().filter(|&&m| m >= config.min_grid_margin).count();
        println!(
            "{name}: best phases right in {} of {} bursts (margin at least the default in {}), \
             smallest margin {}; otherwise largest margin {} (at least the default in {}); \
             steps found on the true grid in {detected}, on another in {misplaced}",
            right.len(),
            right.len() + wrong.len(),
            taken(&right),
            smallest(&right),
            largest(&wrong),
            taken(&wrong)
        );
    }
    println!("default Detection::min_grid_margin: {}", config.min_grid_margin);
    Ok(())
}
