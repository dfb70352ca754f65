//! The MuJoCo G1 behind the [`Robot`] interface: the training scene, the
//! obstacle pool placed from a layout, the ToF groups cast by the same code
//! the env uses, physics stepped at its own rate (200 Hz) underneath the
//! 50 Hz loop. This is sim2sim: the runtime cannot tell it from a robot
//! except that the sim also reports ground-truth contacts.
use crate::robot::{check_command, damping_command, JointCommand, Odometry, Robot, RobotError, RobotReading};
use lpnav_mujoco::{Data, Model};
use lpnav_nav::raygrid::{RaySensor, SensorConfig};
use lpnav_nav::{seeded_rng, NavRng};
use lpnav_proto::layout::LayoutSpec;
use lpnav_sim::layouts::ObstaclePool;
use lpnav_sim::robot::{set_pd_gains, RobotConfig, G1};
use lpnav_sim::state::RobotState;
use lpnav_sim::tof::TofCaster;
use serde::{Deserialize, Serialize};

/// Settings of the simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimRobotConfig {
    /// Physics step, s. 0.005 (200 Hz): the training env's rate, so the
    /// backbone meets the dynamics it was trained on.
    pub physics_dt: f64,
    /// Contact force above which a touch counts as a hard collision, N
    /// (the training termination's threshold).
    pub hard_collision_force_n: f64,
    /// Seed of the robot's draws: its start pose and the ToF noise.
    /// `lpnav deploy --seed S` adds S, so one config gives ten different
    /// starts for ten seeds.
    pub seed: u64,
    /// Each joint starts up to this far (uniform) off the nominal pose, rad.
    /// 0.02: a robot lowered off its gantry never stands on the exact pose
    /// either, and without it every seed of a flat-ground run is the same
    /// run (the backbone and the physics are deterministic).
    pub start_joint_noise_rad: f64,
    /// Run the deploy's stand-up (`[stand_up]`) before the backbone, as a
    /// real G1 does. false: the sim robot starts at the training start pose
    /// and the backbone engages at once, as in a training episode.
    pub stand_up: bool,
}

impl Default for SimRobotConfig {
    fn default() -> Self {
        Self { physics_dt: 0.005, hard_collision_force_n: 350.0, seed: 0, start_joint_noise_rad: 0.02, stand_up: false }
    }
}

/// The simulated G1.
pub struct SimRobot {
    cfg: SimRobotConfig,
    model: Model,
    data: Data,
    g1: G1,
    layout: LayoutSpec,
    pool_geoms: Vec<usize>,
    caster: TofCaster,
    sensor: RaySensor,
    rng: NavRng,
    state: RobotState,
    gains: (Vec<f64>, Vec<f64>),
    fresh: bool,
    safe_stops: u64,
}

impl SimRobot {
    /// The G1 standing at the layout's spawn, obstacles placed.
    pub fn new(
        base: &Model,
        robot: &RobotConfig,
        sensors: &SensorConfig,
        layout: &LayoutSpec,
        cfg: SimRobotConfig,
    ) -> Result<Self, RobotError> {
        let setup = |reason: String| RobotError::Setup { robot: "sim".into(), reason };
        if !(cfg.physics_dt > 0.0 && cfg.physics_dt.is_finite()) {
            return Err(setup(format!("sim.physics_dt = {} must be a positive number of seconds", cfg.physics_dt)));
        }
        if !(cfg.start_joint_noise_rad >= 0.0 && cfg.start_joint_noise_rad.is_finite()) {
            return Err(setup(format!(
                "sim.start_joint_noise_rad = {} must be a non-negative angle in rad",
                cfg.start_joint_noise_rad
            )));
        }
        let mut model = base.try_clone().ok_or_else(|| setup("could not copy the MuJoCo model".into()))?;
        model.set_timestep(cfg.physics_dt);
        let g1 = G1::configure(&mut model, robot).map_err(|e| setup(e.to_string()))?;
        let pool = ObstaclePool::find(&model);
        let sensor = RaySensor::new(sensors).map_err(|e| setup(e.to_string()))?;
        let caster = TofCaster::from_geometry(sensor.geometry(), sensors.grid.range_m).with_floor(sensors.floor.returns);
        let mut data = Data::new(&model);
        let sp = layout.spawn;
        g1.reset_pose(&model, &mut data, sp.x as f64, sp.y as f64, sp.yaw as f64);
        let mut rng = seeded_rng(cfg.seed);
        lpnav_sim::randomize::perturb_joints(&mut data, &g1, cfg.start_joint_noise_rad, &mut rng);
        pool.apply(&mut model, &mut data, layout).map_err(|e| setup(e.to_string()))?;
        data.forward(&model);
        let mut state = RobotState::default();
        RobotState::read(&model, &data, &g1, &mut state);
        let gains = (g1.kp.clone(), g1.kd.clone());
        let mut robot = Self {
            rng,
            cfg,
            pool_geoms: pool.geoms.clone(),
            layout: layout.clone(),
            model,
            data,
            g1,
            caster,
            sensor,
            state,
            gains,
            fresh: false,
            safe_stops: 0,
        };
        robot.sense(0.0);
        Ok(robot)
    }

    /// Runs this robot with another model's joint table: its nominal pose,
    /// PD gains and action scale. The mesh G1 derives other gains from its
    /// own armature (0.01 on every joint, where the training model has
    /// 0.0036-0.025), but a real G1 gets the gains the deploy sends, which
    /// are the training robot's; so sim2sim on the mesh model must too.
    pub fn use_joint_table_of(&mut self, table: &G1) -> Result<(), RobotError> {
        if table.joint_names != self.g1.joint_names {
            return Err(RobotError::Setup {
                robot: "sim".into(),
                reason: format!(
                    "the joint table's joints {:?} are not this model's {:?}",
                    table.joint_names, self.g1.joint_names
                ),
            });
        }
        self.g1.q0.clone_from(&table.q0);
        self.g1.kp.clone_from(&table.kp);
        self.g1.kd.clone_from(&table.kd);
        self.g1.action_scale.clone_from(&table.action_scale);
        set_pd_gains(&mut self.model, &table.kp, &table.kd);
        self.gains = (table.kp.clone(), table.kd.clone());
        Ok(())
    }

    /// Joint names, actuator order (owned, for building a planner).
    pub fn joint_names_owned(&self) -> Vec<String> {
        self.g1.joint_names.clone()
    }
    /// The robot's joint table (nominal pose, gains, action scale).
    pub fn g1(&self) -> &G1 {
        &self.g1
    }
    pub fn layout(&self) -> &LayoutSpec {
        &self.layout
    }
    /// The full simulated state (ground truth).
    pub fn truth(&self) -> &RobotState {
        &self.state
    }
    /// The PD gains in force (kp, kd), actuator order.
    pub fn gains(&self) -> (&[f64], &[f64]) {
        (&self.gains.0, &self.gains.1)
    }
    /// How often [`Robot::safe_stop`] was commanded.
    pub fn safe_stops(&self) -> u64 {
        self.safe_stops
    }

    fn sense(&mut self, dt: f32) {
        let (model, data, state, caster) = (&self.model, &self.data, &self.state, &self.caster);
        let (boxes, geoms) = (&self.layout.obstacles, &self.pool_geoms);
        let (_, fresh) = self
            .sensor
            .observe(dt, &mut self.rng, |out| caster.cast(model, data, state.base_pos, &state.base_rot, boxes, geoms, out));
        self.fresh |= fresh;
    }
}

impl Robot for SimRobot {
    fn name(&self) -> &str {
        "sim"
    }
    fn joint_names(&self) -> &[String] {
        &self.g1.joint_names
    }

    fn read_state(&mut self) -> Result<RobotReading, RobotError> {
        let s = &self.state;
        Ok(RobotReading {
            time_s: self.data.time(),
            joint_pos: s.joint_pos.clone(),
            joint_vel: s.joint_vel.clone(),
            ang_vel_body: s.ang_vel_body,
            base_quat: s.base_quat,
            projected_gravity: s.projected_gravity,
            yaw: s.yaw,
            odometry: Some(Odometry { base_pos: s.base_pos, lin_vel_body: s.lin_vel_body }),
            foot_contacts: s.foot_contact,
            contact_brush: s.body_obstacle_contact || s.foot_obstacle_contact,
            hard_collision: s.obstacle_force > self.cfg.hard_collision_force_n,
        })
    }

    fn read_rays(&mut self, out: &mut [f32]) -> Result<bool, RobotError> {
        let held = self.sensor.held();
        let n = out.len().min(held.len());
        out[..n].copy_from_slice(&held[..n]);
        Ok(std::mem::take(&mut self.fresh))
    }

    fn send(&mut self, command: &JointCommand) -> Result<(), RobotError> {
        check_command("sim", self.g1.q0.len(), command)?;
        if command.kp != self.gains.0 || command.kd != self.gains.1 {
            set_pd_gains(&mut self.model, &command.kp, &command.kd);
            self.gains = (command.kp.clone(), command.kd.clone());
        }
        self.data.ctrl_mut().copy_from_slice(&command.q_target);
        Ok(())
    }

    fn safe_stop(&mut self, damping_kd: f64) -> Result<(), RobotError> {
        let joints = self.g1.q0.len();
        self.send(&damping_command(&self.state.joint_pos, joints, damping_kd))?;
        self.safe_stops += 1;
        Ok(())
    }

    fn needs_stand_up(&self) -> bool {
        self.cfg.stand_up
    }

    fn advance(&mut self, dt: f64) -> Result<(), RobotError> {
        let steps = (dt / self.cfg.physics_dt).round().max(1.0) as usize;
        for _ in 0..steps {
            self.data.step(&self.model);
        }
        if self.data.diverged() {
            return Err(RobotError::Diverged { robot: "sim".into(), time_s: self.data.time() });
        }
        RobotState::read(&self.model, &self.data, &self.g1, &mut self.state);
        self.sense(dt as f32);
        Ok(())
    }
}
