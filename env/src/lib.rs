//! The gym-style kick environment: one episode is one kick. The action is the kick DMP's weight
//! vector (raw, or an offset from the imitated kick's weights scaled from [−1, 1]); the reward is
//! the ball's distance along the kick direction, with penalties for a fall and for the ZMP
//! leaving the support polygon.
//!
//! - **Contexts** ([`KickContext`]): the ball's offset from its nominal place (the DMP goal moves
//!   with it) and the kick speed (the DMP goal velocity scales), set in the config or per reset.
//! - **Domain randomisation** (seeded, optional): ball placement noise, a spread of the servos'
//!   stiffness and damping, a spread of the turf's rolling resistance.
//! - **Per-step costs** for PI²: each step's info holds, per 10 ms cycle, the ZMP's distance
//!   outside the support polygon, the joint effort and the DMP's normalised basis activations.
//! - [`BatchEvaluator`] runs many episodes on a rayon pool, one env per thread, with per-episode
//!   seeds derived from (seed, index): the results do not depend on the thread count.
#![warn(missing_docs)]

#[cfg(feature = "python")]
mod python;

use nalgebra::Vector3;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
pub use nao_kick_sim::motion::dmp_kick::KickContext;
use nao_kick_sim::motion::dmp_kick::{DmpKick, DmpKickFile};
use nao_kick_sim::motion::kick_engine::KickSettings;
use nao_kick_sim::motion::kick_run::{run_kick, KickOutcome};
use nao_kick_sim::motion::DmpSettings;
use nao_kick_sim::{SimError, World, WorldConfig};
use serde::{Deserialize, Serialize};

/// The shipped hand-crafted kick that the default action space is centred on.
pub const DEFAULT_KICK: &str = include_str!("../../configs/kicks/sim_forward.toml");

/// Errors of the environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The action has the wrong length or non-finite entries; the env stays usable.
    #[error("bad action: {0}")]
    BadAction(String),
    /// A simulator error (config, physics blow-up is turned into a penalised reward instead).
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// How an action becomes DMP weights.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// The action is the weight vector itself (dimension-major: x, y, z blocks).
    Raw,
    /// w = w_imitated + a ⊙ s with a ∈ [−1, 1] (clipped) and s_i = `scale` × the RMS of the
    /// imitated weights of the same dimension.
    Offset {
        /// Relative scale.
        scale: f64,
    },
}

/// Reward terms.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// Added when the robot falls (or the physics blows up).
    pub fall_penalty: f64,
    /// Subtracted per metre the true ZMP leaves the support polygon.
    pub zmp_penalty_per_m: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            fall_penalty: -1.0,
            zmp_penalty_per_m: 10.0,
        }
    }
}

/// Environment settings.
#[derive(Clone, Debug)]
pub struct KickEnvConfig {
    /// The world.
    pub world: WorldConfig,
    /// The hand-crafted kick whose DMP imitation centres the action space.
    pub base_kick: BezierKick,
    /// A DMP kick file (e.g. a learned kick from a run folder) that centres the action space
    /// instead of the imitation of `base_kick`.
    pub base_dmp: Option<DmpKickFile>,
    /// DMP settings of the imitation.
    pub dmp: DmpSettings,
    /// Action mapping.
    pub action: ActionMode,
    /// Reward terms.
    pub reward: RewardConfig,
    /// Kicking leg.
    pub leg: Side,
    /// Longest roll of the ball after the kick, s.
    pub max_roll_s: f64,
    /// Ball placement noise: each reset moves the ball by U(±noise) in x and y (seeded), m.
    pub ball_noise_m: f64,
    /// Motor spread: each reset scales every leg servo's kp and kd by U(1 ± spread) (seeded).
    pub motor_spread: f64,
    /// Turf spread: each reset scales the rolling resistance by U(1 ± spread) (seeded).
    pub turf_spread: f64,
    /// The context of every episode unless a reset names another.
    pub context: KickContext,
}

impl Default for KickEnvConfig {
    fn default() -> Self {
        KickEnvConfig {
            world: WorldConfig::embedded(),
            base_kick: BezierKick::from_toml_str(
                DEFAULT_KICK,
                "<embedded configs/kicks/sim_forward.toml>",
            )
            .expect("the shipped kick is valid"),
            dmp: DmpSettings {
                n_weights: 30,
                final_phase: 0.1,
                ..DmpSettings::default()
            },
            base_dmp: None,
            action: ActionMode::Offset { scale: 0.5 },
            reward: RewardConfig::default(),
            leg: Side::Right,
            max_roll_s: 10.0,
            ball_noise_m: 0.0,
            motor_spread: 0.0,
            turf_spread: 0.0,
            context: KickContext::default(),
        }
    }
}

/// The result of one step (one kick).
#[derive(Clone, Debug, Serialize)]
pub struct StepResult {
    /// Reward.
    pub reward: f64,
    /// Always true: an episode is one kick.
    pub terminated: bool,
    /// Always false.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// What happened in a step.
#[derive(Clone, Debug, Serialize)]
pub struct StepInfo {
    /// The kick's outcome (ball rest, distance, direction, fall, ZMP margin, tilt, …).
    pub outcome: Option<KickOutcome>,
    /// Distance along the kick direction, m.
    pub distance_term: f64,
    /// Fall penalty applied.
    pub fall_term: f64,
    /// ZMP penalty applied.
    pub zmp_term: f64,
    /// A physics blow-up, if one ended the episode.
    pub blow_up: Option<String>,
    /// Physics steps simulated.
    pub physics_steps: u64,
    /// Wall time, s.
    pub wall_seconds: f64,
    /// The context the kick ran in.
    pub context: KickContext,
    /// The episode's seed.
    pub seed: u64,
    /// Per-cycle costs (PI²), one per 10 ms cycle of the motion.
    pub step_costs: Vec<StepCost>,
}

/// One cycle's costs and the DMP basis activations at that cycle.
#[derive(Clone, Debug, Serialize)]
pub struct StepCost {
    /// Time since the motion started, s.
    pub time_s: f64,
    /// Distance of the contact ZMP outside the support polygon, m (0 inside).
    pub zmp_outside_m: f64,
    /// Joint effort Σ τ² over the leg servos, N²·m².
    pub effort: f64,
    /// Normalised basis activations of the DMP at this cycle's phase (all 0 outside the DMP's
    /// part of the kick), one per weight of one dimension.
    pub activations: Vec<f64>,
}

/// The kick environment.
pub struct KickEnv {
    cfg: KickEnvConfig,
    world: World,
    kin: Kinematics,
    base: DmpKickFile,
    scales: Vec<f64>,
    seed: u64,
    context: KickContext,
    nominal_rr: f64,
}

impl KickEnv {
    /// Builds the world and imitates the base kick.
    pub fn new(cfg: KickEnvConfig) -> Result<Self, EnvError> {
        cfg.context.validate()?;
        for (name, v) in [
            ("ball_noise_m", cfg.ball_noise_m),
            ("motor_spread", cfg.motor_spread),
            ("turf_spread", cfg.turf_spread),
        ] {
            if !(v.is_finite() && v >= 0.0) || (name != "ball_noise_m" && v >= 1.0) {
                return Err(EnvError::Sim(SimError::InvalidInput(format!(
                    "env config `{name}` must be in [0, 1), got {v}"
                ))));
            }
        }
        let cfg_context = cfg.context;
        let nominal_rr = cfg.world.turf.rolling_resistance;
        let world = World::new(&cfg.world)?;
        let kin = Kinematics::new(world.description())?;
        let base = match &cfg.base_dmp {
            Some(f) => DmpKick::new(f.clone())?.file,
            None => DmpKick::imitate(&cfg.base_kick, &cfg.dmp)?.file,
        };
        let n = base.dmp.settings.n_weights;
        let scales = base
            .dmp
            .weights
            .iter()
            .flat_map(|w| {
                let rms = (w.iter().map(|x| x * x).sum::<f64>() / w.len() as f64).sqrt();
                std::iter::repeat_n(rms, n)
            })
            .collect();
        Ok(KickEnv {
            cfg,
            world,
            kin,
            base,
            scales,
            seed: 0,
            context: cfg_context,
            nominal_rr,
        })
    }

    /// Length of the action vector.
    pub fn action_dim(&self) -> usize {
        self.base.dmp.flat_weights().len()
    }

    /// The imitated kick's weights.
    pub fn base_weights(&self) -> Vec<f64> {
        self.base.dmp.flat_weights()
    }

    /// Length of the observation vector: ball position relative to the kick sole (x, y), the
    /// requested kick speed and direction (rad from +x), then the measured joint angles.
    pub fn observation_dim(&self) -> usize {
        4 + nao_kick_sim::joints::NUM_JOINTS
    }

    /// Starts an episode in the config's context: robot in the stand pose, ball in front of the
    /// kick foot (moved by the context and the seeded noise). Returns the observation (see
    /// [`Self::observation_dim`]).
    pub fn reset(&mut self, seed: u64) -> Vec<f64> {
        let c = self.cfg.context;
        self.reset_with(seed, c)
            .expect("the config's context was checked when the env was built")
    }

    /// Starts an episode in the given context.
    pub fn reset_with(&mut self, seed: u64, context: KickContext) -> Result<Vec<f64>, EnvError> {
        context.validate()?;
        self.seed = seed;
        self.context = context;
        self.place(seed);
        let ball = self.world.ball_position();
        let foot = self.world.sole_poses()[if self.cfg.leg == Side::Left { 0 } else { 1 }]
            .translation
            .vector;
        let mut obs = vec![ball.x - foot.x, ball.y - foot.y, context.speed, 0.0];
        obs.extend(self.world.sensors().joint_angles.iter().copied());
        Ok(obs)
    }

    /// The current episode's context.
    pub fn context(&self) -> KickContext {
        self.context
    }

    fn place(&mut self, seed: u64) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let c = self.context;
        let mut p =
            self.world.ball_start() + Vector3::new(c.ball_offset_m[0], c.ball_offset_m[1], 0.0);
        let n = self.cfg.ball_noise_m;
        if n > 0.0 {
            p.x += rng.random_range(-n..n);
            p.y += rng.random_range(-n..n);
        }
        if self.cfg.leg == Side::Left {
            p.y = -p.y;
        }
        let mut scale = [1.0; nao_kick_sim::joints::NUM_JOINTS];
        if self.cfg.motor_spread > 0.0 {
            let m = self.cfg.motor_spread;
            for j in nao_kick_sim::joints::Joint::LEGS {
                scale[j.index()] = 1.0 + rng.random_range(-m..m);
            }
        }
        let rr = if self.cfg.turf_spread > 0.0 {
            let t = self.cfg.turf_spread;
            self.nominal_rr * (1.0 + rng.random_range(-t..t))
        } else {
            self.nominal_rr
        };
        // all finite and positive by construction (spreads < 1, checked in `new`)
        let _ = self.world.set_servo_scale(&scale);
        let _ = self.world.set_rolling_resistance(rr);
        self.world.reset(seed);
        let _ = self.world.set_ball(p, Vector3::zeros(), false);
    }

    /// The kick file for an action (to save a learned kick).
    pub fn kick_file_for(
        &self,
        action: &[f64],
        name: &str,
        source: &str,
    ) -> Result<DmpKickFile, EnvError> {
        let mut f = self.base.clone();
        f.dmp.set_flat_weights(&self.weights_for(action)?)?;
        f.name = name.into();
        f.source = source.into();
        Ok(f)
    }

    /// The DMP weights an action stands for.
    pub fn weights_for(&self, action: &[f64]) -> Result<Vec<f64>, EnvError> {
        let d = self.action_dim();
        if action.len() != d {
            return Err(EnvError::BadAction(format!(
                "expected {d} values, got {}",
                action.len()
            )));
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::BadAction(format!("action[{i}] is {}", action[i])));
        }
        Ok(match self.cfg.action {
            ActionMode::Raw => action.to_vec(),
            ActionMode::Offset { scale } => self
                .base_weights()
                .iter()
                .zip(action)
                .zip(&self.scales)
                .map(|((w, a), s)| w + a.clamp(-1.0, 1.0) * s * scale)
                .collect(),
        })
    }

    /// Runs one kick with the action's weights; the episode ends with it.
    pub fn step(&mut self, action: &[f64]) -> Result<StepResult, EnvError> {
        let w = self.weights_for(action)?;
        let t0 = std::time::Instant::now();
        let mut file = self.base.clone();
        file.dmp.set_flat_weights(&w)?;
        let r = self.cfg.reward.clone();
        let context = self.context;
        let (outcome, blow_up, activations) = match DmpKick::with_context(file, context) {
            Ok(kick) => {
                self.place(self.seed);
                let settings = KickSettings::for_world(self.world.config());
                match run_kick(
                    &mut self.world,
                    &self.kin,
                    &kick,
                    self.cfg.leg,
                    settings,
                    self.cfg.max_roll_s,
                    None,
                ) {
                    Ok(o) => {
                        let acts = o
                            .cycles
                            .iter()
                            .map(|c| basis_at(&kick, c.trajectory_time_s))
                            .collect();
                        (Some(o), None, acts)
                    }
                    Err(e) => (None, Some(e.to_string()), Vec::new()),
                }
            }
            Err(e) => (None, Some(e.to_string()), Vec::new()),
        };
        let step_costs = outcome
            .as_ref()
            .map(|o| {
                o.cycles
                    .iter()
                    .zip(activations)
                    .map(|(c, a)| StepCost {
                        time_s: c.time_s,
                        zmp_outside_m: c.zmp_outside_m,
                        effort: c.effort,
                        activations: a,
                    })
                    .collect()
            })
            .unwrap_or_default();
        let (distance_term, fall_term, zmp_term) = match &outcome {
            Some(o) => {
                let along = o.ball_rest[0] - o.ball_start[0];
                let fell = o.fell.is_some();
                (
                    if fell { 0.0 } else { along },
                    if fell { r.fall_penalty } else { 0.0 },
                    -r.zmp_penalty_per_m * o.max_zmp_outside_m,
                )
            }
            None => (0.0, r.fall_penalty, 0.0),
        };
        let reward = distance_term + fall_term + zmp_term;
        Ok(StepResult {
            reward: if reward.is_finite() {
                reward
            } else {
                r.fall_penalty
            },
            terminated: true,
            truncated: false,
            info: StepInfo {
                outcome,
                distance_term,
                fall_term,
                zmp_term,
                blow_up,
                physics_steps: self.world.physics_steps(),
                wall_seconds: t0.elapsed().as_secs_f64(),
                context,
                seed: self.seed,
                step_costs,
            },
        })
    }

    /// The world (for inspection).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Where the ball lies after a reset (world frame), m.
    pub fn ball_start(&self) -> Vector3<f64> {
        self.world.ball_start()
    }
}

/// The DMP's normalised basis activations at time `t` along the kick trajectory (zeros outside the
/// DMP's part).
fn basis_at(kick: &DmpKick, t: f64) -> Vec<f64> {
    let dmp = &kick.file.dmp;
    let n = dmp.settings.n_weights;
    let mut out = vec![0.0; n];
    if t >= 0.0 && t <= kick.strike_end_s() + 1e-9 {
        let s = (-dmp.settings.alpha_s() * t / dmp.tau).exp();
        dmp.basis.normalised(s, &mut out);
    }
    out
}

/// Runs batches of episodes in parallel: a rayon pool of `threads` workers, each with its own env
/// built once. Episode `i` of a batch with seed `seed` is reset with
/// `evaluation_seed(seed, 0, i)`, so results are bit-identical for any thread count.
pub struct BatchEvaluator {
    envs: Vec<std::sync::Mutex<KickEnv>>,
    pool: rayon::ThreadPool,
    dim: usize,
}

impl BatchEvaluator {
    /// Builds `threads` envs from the config (≥ 1 thread).
    pub fn new(cfg: KickEnvConfig, threads: usize) -> Result<Self, EnvError> {
        if threads == 0 {
            return Err(EnvError::Sim(SimError::InvalidInput(
                "threads must be ≥ 1".into(),
            )));
        }
        let first = KickEnv::new(cfg.clone())?;
        let dim = first.action_dim();
        let mut envs = vec![std::sync::Mutex::new(first)];
        for _ in 1..threads {
            envs.push(std::sync::Mutex::new(KickEnv::new(cfg.clone())?));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| {
                EnvError::Sim(SimError::InvalidInput(format!(
                    "cannot start {threads} threads: {e}"
                )))
            })?;
        Ok(BatchEvaluator { envs, pool, dim })
    }

    /// Action length.
    pub fn action_dim(&self) -> usize {
        self.dim
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.envs.len()
    }

    /// One episode per action, in the config's context. Every action is checked before any
    /// episode runs; a bad one is an error naming its row.
    pub fn evaluate(&self, actions: &[Vec<f64>], seed: u64) -> Result<Vec<StepResult>, EnvError> {
        self.evaluate_in(actions, seed, None)
    }

    /// One episode per action in the given context (None: the config's).
    pub fn evaluate_in(
        &self,
        actions: &[Vec<f64>],
        seed: u64,
        context: Option<KickContext>,
    ) -> Result<Vec<StepResult>, EnvError> {
        use rayon::prelude::*;
        if let Some(c) = &context {
            c.validate()?;
        }
        for (i, a) in actions.iter().enumerate() {
            if a.len() != self.dim {
                return Err(EnvError::BadAction(format!(
                    "row {i}: expected {} values, got {}",
                    self.dim,
                    a.len()
                )));
            }
            if let Some(j) = a.iter().position(|x| !x.is_finite()) {
                return Err(EnvError::BadAction(format!(
                    "row {i}: action[{j}] is {}",
                    a[j]
                )));
            }
        }
        self.pool.install(|| {
            actions
                .par_iter()
                .enumerate()
                .map(|(i, a)| {
                    let episode_seed = nao_kick_optim::seed::evaluation_seed(seed, 0, i as u64);
                    self.with_free_env(|env| {
                        let c = context.unwrap_or(env.cfg.context);
                        env.reset_with(episode_seed, c)?;
                        env.step(a)
                    })
                })
                .collect()
        })
    }

    fn with_free_env<T>(&self, f: impl FnOnce(&mut KickEnv) -> T) -> T {
        // at most `threads` episodes run at once, so one env is always free
        loop {
            for e in &self.envs {
                if let Ok(mut env) = e.try_lock() {
                    return f(&mut env);
                }
            }
            std::thread::yield_now();
        }
    }
}
