//! The operators' adjoints are exact: <H x, y> = <x, H^T y>.

mod common;

use common::{Rng, motions};
use imaging::Image;
use imaging::geometry::Transform;
use imaging::warp::Interpolation;
use ndarray::Array2;
use srrecon::operator::{Operator, OperatorConfig};
use srrecon::psf::Psf;

fn random(dim: (usize, usize), rng: &mut Rng) -> Image {
    Array2::from_shape_fn(dim, |_| (255.0 * rng.uniform()) as f32)
}

fn dot(a: &Image, b: &Image) -> f64 {
    a.iter().zip(b.iter()).map(|(a, b)| *a as f64 * *b as f64).sum()
}

fn check_adjoint(op: &Operator, rng: &mut Rng) {
    let x = random(op.hr_dim(), rng);
    let ys: Vec<Image> = (0..op.len())
        .map(|k| random(op.frame_dim(k).unwrap(), rng))
        .collect();
    let hx = op.forward(x.view()).unwrap();
    let hty = op.adjoint(&ys).unwrap();
    let lhs: f64 = hx.iter().zip(&ys).map(|(a, b)| dot(a, b)).sum();
    let rhs = dot(&x, &hty);
    let rel = (lhs - rhs).abs() / lhs.abs();
    assert!(
        rel < 1e-4,
        "stacked: <Hx,y> = {lhs}, <x,H^T y> = {rhs}, rel {rel:e}"
    );
    for (k, y) in ys.iter().enumerate() {
        let a = dot(&op.forward_frame(k, x.view()).unwrap(), y);
        let b = dot(&x, &op.adjoint_frame(k, y.view()).unwrap());
        assert!((a - b).abs() / a.abs() < 1e-4, "frame {k}: {a} vs {b}");
    }
}

#[test]
fn adjoint_is_exact_for_every_psf_scale_and_kernel() {
    let mut rng = Rng::new(7);
    let lr = (21, 27);
    let psfs = [
        Psf::None,
        Psf::Gaussian { sigma: 2f64.sqrt() },
        Psf::Box { width: 2.2 },
    ];
    for &scale in &[1.8, 2.0, 2.2] {
        for psf in psfs {
            for interp in [
                Interpolation::Bicubic,
                Interpolation::Bilinear,
                Interpolation::Nearest,
            ] {
                let cfg = OperatorConfig {
                    scale,
                    psf,
                    interpolation: interp,
                    ..Default::default()
                };
                let t = motions(3, lr, 11);
                let op = Operator::new(lr, &[lr; 3], &t, None, &cfg).unwrap();
                check_adjoint(&op, &mut rng);
            }
        }
    }
}

#[test]
fn adjoint_is_exact_with_gains_projective_motion_and_other_frame_sizes() {
    let mut rng = Rng::new(3);
    let lr = (24, 20);
    let dims = [lr, (18, 25), (30, 22)];
    let t = vec![
        Transform::identity(),
        Transform::from_matrix([[1.01, 0.02, 1.3], [-0.01, 0.99, -2.1], [4e-4, -3e-4, 1.0]]).unwrap(),
        Transform::similarity(1.05, 0.1, -3.0, 2.0),
    ];
    let gains: Vec<Option<Image>> = dims
        .iter()
        .enumerate()
        .map(|(k, &d)| (k > 0).then(|| Array2::from_shape_fn(d, |(y, x)| 0.6 + 0.01 * (x + 2 * y) as f32)))
        .collect();
    let cfg = OperatorConfig {
        scale: 2.2,
        psf: Psf::Gaussian { sigma: 1.2 },
        ..Default::default()
    };
    let mut op = Operator::new(lr, &dims, &t, Some(&gains), &cfg).unwrap();
    check_adjoint(&op, &mut rng);
    // spatially varying blur on two of the frames (the third keeps the plain PSF)
    let hr = op.hr_dim();
    for k in [0, 2] {
        let field = Array2::from_shape_fn(hr, |(y, x)| 0.3 * k as f32 + 0.02 * (x + y) as f32);
        op.set_blur_field(k, Some(field.view())).unwrap();
    }
    check_adjoint(&op, &mut rng);
    // a subset is the same model restricted to its frames (gains and blur fields kept)
    let x = random(hr, &mut rng);
    let all = op.forward(x.view()).unwrap();
    let sub = op.subset(&[2, 0]).unwrap();
    assert_eq!(sub.len(), 2);
    assert_eq!(sub.hr_dim(), hr);
    let part = sub.forward(x.view()).unwrap();
    assert_eq!(part[0], all[2]);
    assert_eq!(part[1], all[0]);
    check_adjoint(&sub, &mut rng);
    assert!(op.subset(&[]).is_err());
    assert!(op.subset(&[0, 3]).is_err());
    // the burst's shared blur stack gives what each frame's own blur gives
    let x = Array2::from_shape_fn(hr, |(y, x)| ((x * 7 + y * 13) % 17) as f32 * 10.0);
    let all = op.forward(x.view()).unwrap();
    for (k, f) in all.iter().enumerate() {
        let one = op.forward_frame(k, x.view()).unwrap();
        assert!(
            f.iter().zip(one.iter()).all(|(a, b)| (a - b).abs() < 1e-3),
            "frame {k}"
        );
    }
    assert!(
        op.set_blur_field(1, Some(Array2::from_elem((3, 3), 1.0f32).view()))
            .is_err()
    );
    assert!(
        op.set_blur_field(1, Some(Array2::from_elem(hr, -1.0f32).view()))
            .is_err()
    );
    check_adjoint(&op, &mut rng);
    assert!(op.set_blur_field(7, None).is_err());
    // a constant field with no PSF is that uniform PSF
    let flat = Array2::from_elem(hr, 1.3f32);
    let with_psf = |psf| Operator::new(lr, &dims, &t, Some(&gains), &OperatorConfig { psf, ..cfg }).unwrap();
    let mut fielded = with_psf(Psf::None);
    for k in 0..dims.len() {
        fielded.set_blur_field(k, Some(flat.view())).unwrap();
    }
    let uniform = with_psf(Psf::Gaussian { sigma: 1.3 });
    // all frames at once: the same operator
    let mut batch = with_psf(Psf::None);
    assert!(batch.set_blur_fields(&[Some(flat.view())]).is_err());
    batch
        .set_blur_fields(&vec![Some(flat.view()); dims.len()])
        .unwrap();
    assert_eq!(
        fielded.forward(x.view()).unwrap(),
        batch.forward(x.view()).unwrap()
    );
    let (a, b) = (
        fielded.forward(x.view()).unwrap(),
        uniform.forward(x.view()).unwrap(),
    );
    for (fa, fb) in a.iter().zip(&b) {
        assert!(fa.iter().zip(fb.iter()).all(|(p, q)| (p - q).abs() < 1e-2));
    }
}

#[test]
fn forward_model_geometry_follows_the_convention() {
    // an HR image that is linear in x: with no blur, LR pixel u of a frame shifted by
    // t must read the HR value at A (u - t), A(p) = S (p + 1/2) - 1/2
    let (lr, scale) = ((16, 16), 1.8);
    let t = vec![Transform::translation(0.4, -0.3)];
    let cfg = OperatorConfig {
        scale,
        psf: Psf::None,
        interpolation: Interpolation::Bilinear,
        ..Default::default()
    };
    let op = Operator::new(lr, &[lr], &t, None, &cfg).unwrap();
    let hr = Array2::from_shape_fn(op.hr_dim(), |(y, x)| (2.0 * x as f32) + 0.5 * y as f32);
    let y = op.forward_frame(0, hr.view()).unwrap();
    for (u, v) in [(5usize, 7usize), (8, 3), (10, 10)] {
        let (px, py) = (
            scale * (u as f64 - 0.4 + 0.5) - 0.5,
            scale * (v as f64 + 0.3 + 0.5) - 0.5,
        );
        let want = 2.0 * px + 0.5 * py;
        assert!(
            (y[[v, u]] as f64 - want).abs() < 1e-3,
            "({u},{v}): {} vs {want}",
            y[[v, u]]
        );
    }
    // the support marks pixels whose footprint (bilinear: 1 HR pixel, no PSF) leaves
    // the grid: u = 0 samples HR x = 1.8 (0 - 0.4 + 0.5) - 0.5 = -0.32 (outside),
    // u = 1 samples 1.48 (inside); a frame shifted by 1.2 LR pixels has u = 1 at
    // 1.8 (1 - 1.2 + 0.5) - 0.5 = 0.04 (outside) and u = 2 at 1.84 (inside)
    let s = op.support(0).unwrap();
    assert_eq!(s[[8, 0]], 0.0);
    assert_eq!(s[[8, 1]], 1.0);
    let far = Operator::new(lr, &[lr], &[Transform::translation(1.2, 0.0)], None, &cfg).unwrap();
    let s = far.support(0).unwrap();
    assert_eq!(s[[8, 1]], 0.0);
    assert_eq!(s[[8, 2]], 1.0);
    assert_eq!(s[[8, 8]], 1.0);
}

#[test]
fn operator_rejects_bad_input() {
    let lr = (10, 10);
    let cfg = OperatorConfig::default();
    assert!(matches!(
        Operator::new(lr, &[], &[], None, &cfg),
        Err(srrecon::Error::NoFrames)
    ));
    assert!(matches!(
        Operator::new(
            lr,
            &[lr],
            &[Transform::identity(), Transform::identity()],
            None,
            &cfg
        ),
        Err(srrecon::Error::SizeMismatch { .. })
    ));
    for s in [1.0, 0.5, -2.0, f64::NAN] {
        let c = OperatorConfig { scale: s, ..cfg };
        assert!(matches!(
            Operator::new(lr, &[lr], &[Transform::identity()], None, &c),
            Err(srrecon::Error::InvalidScale(_))
        ));
    }
    let mut gain = Array2::from_elem(lr, 1.0f32);
    gain[[2, 3]] = f32::NAN;
    assert!(matches!(
        Operator::new(lr, &[lr], &[Transform::identity()], Some(&[Some(gain)]), &cfg),
        Err(srrecon::Error::NonFinite { .. })
    ));
    let op = Operator::new(lr, &[lr], &[Transform::identity()], None, &cfg).unwrap();
    assert!(op.forward(Array2::zeros((3, 3)).view()).is_err());
    assert!(op.adjoint(&[]).is_err());
}
