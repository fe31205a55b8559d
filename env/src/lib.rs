//! The gym-style kick environment: one episode is one kick. The action is the kick DMP's weight
//! vector (raw, or an offset from the imitated kick's weights scaled from [−1, 1]); the reward is
//! the ball's distance along the kick direction, with penalties for a fall and for the ZMP
//! leaving the support polygon.
//!
//! Work in progress (the kick engine under it is not finished): reset/step, the action mapping,
//! the reward terms and bad-action handling are in place; contexts, per-step costs for PI² and
//! domain randomisation are to come.
#![warn(missing_docs)]

use nalgebra::Vector3;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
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
            action: ActionMode::Offset { scale: 0.5 },
            reward: RewardConfig::default(),
            leg: Side::Right,
            max_roll_s: 10.0,
            ball_noise_m: 0.0,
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
}

/// The kick environment.
pub struct KickEnv {
    cfg: KickEnvConfig,
    world: World,
    kin: Kinematics,
    base: DmpKickFile,
    scales: Vec<f64>,
    seed: u64,
}

impl KickEnv {
    /// Builds the world and imitates the base kick.
    pub fn new(cfg: KickEnvConfig) -> Result<Self, EnvError> {
        let world = World::new(&cfg.world)?;
        let kin = Kinematics::new(world.description())?;
        let base = DmpKick::imitate(&cfg.base_kick, &cfg.dmp)?.file;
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

    /// Starts an episode: robot in the stand pose, ball in front of the kick foot. Returns the
    /// observation: ball position relative to the kick foot's sole centre (x, y, m) and the
    /// measured joint angles.
    pub fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.seed = seed;
        self.place(seed);
        let ball = self.world.ball_position();
        let foot = self.world.sole_poses()[if self.cfg.leg == Side::Left { 0 } else { 1 }]
            .translation
            .vector;
        let mut obs = vec![ball.x - foot.x, ball.y - foot.y];
        obs.extend(self.world.sensors().joint_angles.iter().copied());
        obs
    }

    fn place(&mut self, seed: u64) {
        use rand::{Rng, SeedableRng};
        self.world.reset(seed);
        let mut p = self.world.ball_start();
        if self.cfg.leg == Side::Left {
            p.y = -p.y;
        }
        let n = self.cfg.ball_noise_m;
        if n > 0.0 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            p.x += rng.random_range(-n..n);
            p.y += rng.random_range(-n..n);
        }
        // finite by construction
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
        let (outcome, blow_up) = match DmpKick::new(file) {
            Ok(kick) => {
                self.place(self.seed);
                match run_kick(
                    &mut self.world,
                    &self.kin,
                    &kick,
                    self.cfg.leg,
                    KickSettings::default(),
                    self.cfg.max_roll_s,
                    None,
                ) {
                    Ok(o) => (Some(o), None),
                    Err(e) => (None, Some(e.to_string())),
                }
            }
            Err(e) => (None, Some(e.to_string())),
        };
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
