//! The installed libtorch runs a real forward and backward pass on CPU.
use tch::{nn, nn::Module, nn::OptimizerConfig, Device, Kind, Tensor};

#[test]
fn tiny_mlp_learns_a_linear_map_on_cpu() {
    tch::manual_seed(0);
    tch::set_num_threads(1);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = nn::seq()
        .add(nn::linear(vs.root() / "l1", 4, 16, Default::default()))
        .add_fn(|x| x.elu())
        .add(nn::linear(vs.root() / "l2", 16, 1, Default::default()));
    let mut opt = nn::Adam::default().build(&vs, 1e-2).unwrap();
    let x = Tensor::randn([256, 4], (Kind::Float, Device::Cpu));
    let w = Tensor::from_slice(&[0.5f32, -1.0, 2.0, 0.25]).reshape([4, 1]);
    let y = x.matmul(&w);
    let first = net.forward(&x).mse_loss(&y, tch::Reduction::Mean).double_value(&[]);
    let mut last = first;
    for _ in 0..300 {
        let loss = net.forward(&x).mse_loss(&y, tch::Reduction::Mean);
        opt.backward_step(&loss);
        last = loss.double_value(&[]);
    }
    assert!(first.is_finite() && last.is_finite());
    assert!(last < 0.05 * first, "loss should fall: {first} -> {last}");
    // Gradients flowed into every parameter.
    for (name, t) in vs.variables() {
        assert!(t.grad().defined(), "{name} has no gradient");
    }
}
