//! The checkpointable Adam: its fused CPU step against the separate
//! clip / step / zero calls, against libtorch ops on f64 (the path CUDA and
//! non-f32 tensors take), and against Adam written out by hand.
use lpnav_model::optim::{Adam, AdamConfig};
use tch::{nn, Device, Kind, Tensor};

/// Deterministic values of the given shape, without libtorch's global
/// generator (tests run in parallel and would race on it).
fn wave(shape: &[i64], phase: f64) -> Tensor {
    let n: i64 = shape.iter().product();
    (Tensor::arange(n, (Kind::Float, Device::Cpu)) * 0.37 + phase).sin().reshape(shape) * 0.1
}

/// A var store with a big parameter (so the fused step splits it across
/// threads) and small ones.
fn store(phase: f64, kind: Kind) -> (nn::VarStore, Vec<Tensor>) {
    let vs = nn::VarStore::new(Device::Cpu);
    let mut net = vs.root().sub("net");
    let shapes: [&[i64]; 3] = [&[700, 300], &[300], &[1]];
    let mut params: Vec<Tensor> = ["big", "bias", "scalar"]
        .iter()
        .zip(shapes)
        .map(|(name, shape)| net.var(name, shape, nn::Init::Const(0.0)))
        .collect();
    tch::no_grad(|| {
        for (i, p) in params.iter_mut().enumerate() {
            p.copy_(&wave(&p.size(), phase + i as f64));
        }
    });
    if kind == Kind::Double {
        // On a sub-path: tch's root-level `VarStore::double` matches no names.
        net.double();
    }
    (vs, params)
}

/// A loss with gradients of very different sizes per element.
fn backward(params: &[Tensor], target: &Tensor) {
    let loss = (&params[0] - target.to_kind(params[0].kind())).square().sum(Kind::Float) * 3.0
        + params[1].sin().sum(Kind::Float)
        + (&params[2] * &params[2]).sum(Kind::Float) * 50.0;
    loss.backward();
}

/// A store and its optimiser, from the same start as every other.
struct Run {
    _vs: nn::VarStore,
    params: Vec<Tensor>,
    adam: Adam,
}

fn run(kind: Kind) -> Run {
    let (vs, params) = store(0.5, kind);
    let adam = Adam::new(&vs, AdamConfig::default());
    Run { _vs: vs, params, adam }
}

fn target() -> Tensor {
    wave(&[700, 300], 3.0) * 20.0
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a.to_kind(Kind::Double) - b.to_kind(Kind::Double)).abs().max().double_value(&[])
}

/// Every parameter of `b` within `tolerance` of its counterpart in `a`, and
/// every gradient of `b` left at zero by its fused step.
fn assert_close_with_zeroed_grads(a: &[Tensor], b: &[Tensor], tolerance: f64, what: &str) {
    for (pa, pb) in a.iter().zip(b) {
        assert!(max_abs_diff(pa, pb) < tolerance, "{what}: parameters differ by {}", max_abs_diff(pa, pb));
        assert_eq!(pb.grad().abs().sum(Kind::Double).double_value(&[]), 0.0, "{what}: gradients left at zero");
    }
}

#[test]
fn fused_step_equals_clip_then_step_then_zero() {
    let target = target();
    let (mut separate, mut fused) = (run(Kind::Float), run(Kind::Float));
    for _ in 0..5 {
        separate.adam.zero_grad();
        backward(&separate.params, &target);
        let norm_a = separate.adam.clip_grad_norm(1.0);
        separate.adam.step(1e-3);
        separate.adam.zero_grad();

        backward(&fused.params, &target);
        let norm_b = fused.adam.clip_step_and_zero(1.0, 1e-3);
        assert!(norm_a > 1.0, "the test must exercise clipping, norm {norm_a}");
        // The parameters drift apart by f32 rounding after the first step.
        assert!((norm_a - norm_b).abs() <= 1e-5 * norm_a, "norms {norm_a} vs {norm_b}");
    }
    assert_close_with_zeroed_grads(&separate.params, &fused.params, 1e-6, "fused vs separate calls");
    assert_eq!(fused.adam.steps(), 5);
}

#[test]
fn fused_f32_step_matches_the_libtorch_ops_path_on_f64() {
    let target = target();
    let (mut f32_run, mut f64_run) = (run(Kind::Float), run(Kind::Double));
    for _ in 0..10 {
        backward(&f32_run.params, &target);
        backward(&f64_run.params, &target);
        let n32 = f32_run.adam.clip_step_and_zero(5.0, 1e-2);
        let n64 = f64_run.adam.clip_step_and_zero(5.0, 1e-2);
        assert!((n32 - n64).abs() < 1e-4 * n64, "norms {n32} vs {n64}");
    }
    assert!(f64_run.params.iter().all(|p| p.kind() == Kind::Double));
    // Ten steps of 1e-2 each: agreement to 1e-5 is f32 rounding.
    assert_close_with_zeroed_grads(&f32_run.params, &f64_run.params, 1e-5, "f32 fused vs f64 ops");
}

#[test]
fn steps_follow_adam_written_out_by_hand() {
    let vs = nn::VarStore::new(Device::Cpu);
    let x = vs.root().var("x", &[1], nn::Init::Const(2.0));
    let mut adam = Adam::new(&vs, AdamConfig::default());
    let (b1, b2, eps, lr, max_norm) = (0.9f64, 0.999f64, 1e-8f64, 0.1f64, 1.0f64);
    let (mut xv, mut m, mut v) = (2.0f64, 0.0f64, 0.0f64);
    for t in 1..=4 {
        // d/dx of 3 x^2 = 6 x: norm above 1, so clipped to 1 / (|g| + 1e-6).
        (&x * &x * 3.0).sum(Kind::Float).backward();
        let norm = adam.clip_step_and_zero(max_norm, lr);
        let g = 6.0 * xv;
        assert!((norm - g.abs()).abs() < 1e-4, "step {t}: norm {norm} vs {g}");
        let g = g * (max_norm / (g.abs() + 1e-6));
        m = b1 * m + (1.0 - b1) * g;
        v = b2 * v + (1.0 - b2) * g * g;
        let step = lr / (1.0 - b1.powi(t));
        xv -= step * m / (v.sqrt() / (1.0 - b2.powi(t)).sqrt() + eps);
        let got = x.double_value(&[0]);
        assert!((got - xv).abs() < 1e-5, "step {t}: {got} vs hand-computed {xv}");
    }
}

#[test]
fn a_non_finite_gradient_skips_the_step_and_clears_the_gradient() {
    let vs = nn::VarStore::new(Device::Cpu);
    let x = vs.root().var("x", &[3], nn::Init::Const(1.0));
    let mut adam = Adam::new(&vs, AdamConfig::default());
    (&x * f64::NAN).sum(Kind::Float).backward();
    let norm = adam.clip_step_and_zero(1.0, 0.1);
    assert!(norm.is_nan(), "norm {norm}");
    assert_eq!(adam.steps(), 0, "no step taken");
    assert_eq!(Vec::<f32>::try_from(&x).unwrap(), vec![1.0; 3], "parameters untouched");
    assert_eq!(x.grad().abs().sum(Kind::Float).double_value(&[]), 0.0, "gradient cleared");
    let moments = adam.state_dict().unwrap();
    assert!(moments.require("exp_avg.x").unwrap().to_f64_vec().iter().all(|&m| m == 0.0), "moments untouched");
}
