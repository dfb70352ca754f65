//! The thread count is process-wide: threads started later (actor worker
//! threads, the autograd engine) use it too. Own test binary, since it
//! changes a global.
#[test]
fn thread_count_applies_to_threads_started_later() {
    lpnav_model::runtime::set_threads(2).unwrap();
    let seen_elsewhere = std::thread::spawn(|| {
        let t = tch::Tensor::ones([1 << 16], (tch::Kind::Float, tch::Device::Cpu));
        let _ = (&t * 2.0).sum(tch::Kind::Float);
        tch::get_num_threads()
    })
    .join()
    .unwrap();
    assert_eq!(seen_elsewhere, 2);
    lpnav_model::runtime::set_threads(1).unwrap();
    assert_eq!(std::thread::spawn(tch::get_num_threads).join().unwrap(), 1);
}
