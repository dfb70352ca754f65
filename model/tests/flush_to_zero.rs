//! Flush-to-zero reaches libtorch's worker threads when it is enabled
//! before they start (its own test binary: the setting is per process
//! thread and must come first).
use std::hint::black_box;
use std::sync::mpsc;
use tch::{Device, Kind, Tensor};

#[test]
fn denormals_flush_on_this_thread_and_in_libtorch_parallel_kernels() {
    let denormal = f32::MIN_POSITIVE / 4.0;
    assert!(denormal > 0.0 && !denormal.is_normal());

    // A thread that exists before the switch keeps the default mode.
    let (go, wait) = mpsc::channel::<()>();
    let before = std::thread::spawn(move || {
        wait.recv().unwrap();
        black_box(denormal) * black_box(1.0f32)
    });

    assert!(lpnav_model::runtime::enable_flush_to_zero(), "x86-64 and aarch64 support FTZ");
    assert!(lpnav_model::runtime::flush_to_zero_enabled());
    go.send(()).unwrap();
    assert_eq!(before.join().unwrap(), denormal, "the flag is per thread");
    assert_eq!(black_box(denormal) * black_box(1.0f32), 0.0);

    // 2^20 elements are split across libtorch's 2 OpenMP threads.
    lpnav_model::runtime::set_threads(2).unwrap();
    let x = Tensor::full([1 << 20], f64::from(denormal), (Kind::Float, Device::Cpu));
    let scaled = &x * 1.0;
    assert_eq!(scaled.count_nonzero(None::<i64>).int64_value(&[]), 0, "denormal inputs read as zero");
    // exp(-100) = 3.7e-44 is denormal: results flush to zero too.
    let underflow = Tensor::full([1 << 20], -100.0, (Kind::Float, Device::Cpu)).exp();
    assert_eq!(underflow.count_nonzero(None::<i64>).int64_value(&[]), 0, "denormal results flush");
}
