//! The layer-level forms lpnav computes its networks in (in-place ELU, an
//! MLP applied to its input parts) against the plain libtorch forms.
use lpnav_model::layers::{elu_in_place, Mlp};
use std::collections::BTreeMap;
use tch::{nn, nn::Module, Device, Kind, Tensor};

fn setup(seed: i64) {
    lpnav_model::runtime::set_threads(1).unwrap();
    tch::manual_seed(seed);
}

/// Every trainable variable's gradient, by name, then zeroed.
fn take_grads(vs: &nn::VarStore) -> BTreeMap<String, Tensor> {
    vs.variables()
        .into_iter()
        .map(|(name, var)| {
            let grad = var.grad().copy();
            let _ = var.grad().zero_();
            (name, grad)
        })
        .collect()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

#[test]
fn in_place_elu_has_the_value_and_gradient_of_elu() {
    setup(3);
    let vs = nn::VarStore::new(Device::Cpu);
    let layer = nn::linear(vs.root() / "layer", 16, 32, Default::default());
    // Spread wide so that both branches of ELU and its exp tail are used.
    let x = Tensor::randn([64, 16], (Kind::Float, Device::Cpu)) * 3.0;
    let upstream = Tensor::randn([64, 32], (Kind::Float, Device::Cpu));

    let plain = layer.forward(&x).elu();
    (&plain * &upstream).sum(Kind::Float).backward();
    let plain_grads = take_grads(&vs);
    let in_place = elu_in_place(layer.forward(&x));
    (&in_place * &upstream).sum(Kind::Float).backward();
    let in_place_grads = take_grads(&vs);

    let negative = plain.lt(0.0).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
    assert!((0.2..0.8).contains(&negative), "the test should exercise both branches, {negative} negative");
    assert_eq!(max_abs_diff(&plain, &in_place), 0.0, "same values");
    for (name, grad) in &plain_grads {
        let scale = grad.abs().max().double_value(&[]).max(1.0);
        let diff = max_abs_diff(grad, &in_place_grads[name]);
        assert!(diff <= 1e-5 * scale, "{name}: gradient differs by {diff} (scale {scale})");
        assert!(grad.abs().sum(Kind::Float).double_value(&[]) > 0.0, "{name}: no gradient reached it");
    }
}

#[test]
fn mlp_on_input_parts_equals_mlp_on_their_concatenation() {
    setup(4);
    let vs = nn::VarStore::new(Device::Cpu);
    let root = vs.root();
    // Data columns (no gradient), then features from a trained layer, then
    // data again: the planner's fusion input has this shape.
    let encoder = nn::linear(&root / "encoder", 12, 6, Default::default());
    let mlp = Mlp::new(&root / "mlp", 5 + 6 + 3, &[32, 16]).unwrap();
    let head = Tensor::randn([40, 5], (Kind::Float, Device::Cpu));
    let raw = Tensor::randn([40, 12], (Kind::Float, Device::Cpu));
    let tail = Tensor::randn([40, 3], (Kind::Float, Device::Cpu));
    let upstream = Tensor::randn([40, 16], (Kind::Float, Device::Cpu));
    let parts = || [head.shallow_clone(), encoder.forward(&raw), tail.shallow_clone()];

    let whole = mlp.forward(&Tensor::cat(&parts(), 1));
    (&whole * &upstream).sum(Kind::Float).backward();
    let whole_grads = take_grads(&vs);
    let by_parts = mlp.forward_concat(&parts());
    (&by_parts * &upstream).sum(Kind::Float).backward();
    let part_grads = take_grads(&vs);

    assert!(max_abs_diff(&whole, &by_parts) <= 1e-5, "outputs differ by {}", max_abs_diff(&whole, &by_parts));
    assert_eq!(whole_grads.len(), 6, "encoder and two MLP layers, weight and bias each");
    for (name, grad) in &whole_grads {
        let diff = max_abs_diff(grad, &part_grads[name]);
        assert!(diff <= 1e-5, "{name}: gradient differs by {diff}");
        assert!(grad.abs().sum(Kind::Float).double_value(&[]) > 0.0, "{name}: no gradient reached it");
    }
    assert!(!head.requires_grad() && !tail.requires_grad());
}

#[test]
fn mlp_on_one_part_is_the_plain_mlp_and_an_empty_mlp_passes_its_input_through() {
    setup(5);
    let vs = nn::VarStore::new(Device::Cpu);
    let mlp = Mlp::new(vs.root() / "mlp", 7, &[9]).unwrap();
    let x = Tensor::randn([4, 7], (Kind::Float, Device::Cpu));
    assert!(max_abs_diff(&mlp.forward(&x), &mlp.forward_concat(&[x.shallow_clone()])) <= 1e-6);

    let identity = Mlp::new(vs.root() / "identity", 7, &[]).unwrap();
    assert_eq!(identity.output_dim(), 7);
    let (a, b) = (x.narrow(1, 0, 3), x.narrow(1, 3, 4));
    assert_eq!(max_abs_diff(&identity.forward_concat(&[a, b]), &x), 0.0);
    assert_eq!(max_abs_diff(&identity.forward(&x), &x), 0.0);
}
