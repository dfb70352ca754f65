//! `TrajectoryChunk::validate` and `DemoChunk::validate` on shapes drawn
//! from the input: each dimension is either a small number or a raw u32
//! (near the wrap-around), and each array gets as many values as its shape
//! promises when that is small. Validation must return, never panic; a
//! chunk it accepts must give whole critic rows of the promised size.
#![no_main]
use libfuzzer_sys::fuzz_target;
use lpnav_proto::messages::{DemoChunk, TrajectoryChunk};
use lpnav_proto::{F32Array, WireMessage};

struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> u8 {
        let (&b, rest) = self.0.split_first().unwrap_or((&0, &[]));
        self.0 = rest;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
    /// Small (0..8) most of the time, a raw u32 when the tag byte says so.
    fn dim(&mut self) -> u32 {
        let tag = self.byte();
        if tag & 0xC0 == 0xC0 {
            self.u32()
        } else {
            u32::from(tag % 8)
        }
    }
    fn array(&mut self, rank: usize) -> F32Array {
        let shape: Vec<u32> = (0..rank).map(|_| self.dim()).collect();
        let numel = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d as usize))
            .unwrap_or(usize::MAX);
        // Mostly the promised count (reaches the later checks), sometimes one off.
        let len = match self.byte() % 4 {
            0 => numel.saturating_add(1),
            1 => numel.saturating_sub(1),
            _ => numel,
        }
        .min(4096);
        let fill = if self.byte() == 0xFF { f32::NAN } else { 0.0 };
        F32Array::new(shape, vec![fill; len])
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input(data);
    // [0] (no behaviour values) or [T, N].
    let values_rank = if input.byte() % 2 == 0 { 1 } else { 2 };
    let chunk = TrajectoryChunk {
        actor_id: "fuzz".into(),
        policy_version: u64::from(input.u32()),
        learner_epoch: 1,
        num_envs: input.dim(),
        num_steps: input.dim(),
        critic_shared_prefix: input.dim(),
        obs: input.array(3),
        critic_obs: input.array(3),
        actions: input.array(3),
        log_probs: input.array(2),
        action_mean: input.array(3),
        action_std: input.array(1),
        values: input.array(values_rank),
        rewards: input.array(2),
        dones: input.array(2),
        timeouts: input.array(2),
        timeout_critic_obs: input.array(2),
        last_critic_obs: input.array(2),
    };
    // The accepted chunk must also agree with its own accessors.
    let _ = chunk.dims();
    let rows = chunk.critic_rows().len();
    if chunk.validate().is_ok() {
        let (_, c, _) = chunk.dims();
        assert_eq!(rows, chunk.num_steps as usize * chunk.num_envs as usize * c);
    }
    let demo = DemoChunk {
        actor_id: "fuzz".into(),
        backbone_version: 0,
        planner_version: 0,
        num_envs: input.dim(),
        num_steps: input.dim(),
        obs: input.array(3),
        labels: input.array(3),
        masks: input.array(2),
        episode_starts: input.array(2),
        student_drove: input.array(2),
    };
    let _ = demo.validate();
});
