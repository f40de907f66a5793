//! Typed configuration of a batchsim run (docs/MODEL.md §1–§7).
//!
//! One serde struct per model, every field documented with meaning, unit and
//! default. `Config::default()` is exactly `configs/default.toml` (a test
//! round-trips the file). A config is assembled from the built-in defaults,
//! an optional TOML file and `--set section.key=value` overrides, then
//! validated once; the hot loops never check parameters again.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which quantity the policy outputs (docs/MODEL.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Approach {
    /// Co-optimisation: action `[P_eng, P_cb]`, observation includes SOC.
    #[default]
    CoOpt,
    /// Sequential approach I: action `P_d`, blended charge-depleting split.
    SeqPower,
    /// Sequential approach II: action `a_d`, inverse dynamics + blended CD.
    SeqAccel,
}

impl Approach {
    /// All approaches, in the paper's order.
    pub const ALL: [Approach; 3] = [Approach::CoOpt, Approach::SeqPower, Approach::SeqAccel];

    /// Number of action dimensions.
    pub fn act_dim(self) -> usize {
        match self {
            Approach::CoOpt => 2,
            _ => 1,
        }
    }

    /// Number of observation values (12 with SOC, 11 without).
    pub fn obs_dim(self) -> usize {
        match self {
            Approach::CoOpt => 12,
            _ => 11,
        }
    }

    /// Kebab-case name as used on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            Approach::CoOpt => "co-opt",
            Approach::SeqPower => "seq-power",
            Approach::SeqAccel => "seq-accel",
        }
    }

    /// Parse a kebab-case name; the error lists the accepted names.
    pub fn parse(s: &str) -> Result<Self> {
        Approach::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                Error::invalid(
                    "approach",
                    s,
                    "one of co-opt, seq-power, seq-accel".to_string(),
                )
            })
    }
}

impl std::fmt::Display for Approach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Road and sensing geometry (docs/MODEL.md §1). Distances `d` are front-bumper
/// distances to the merge point, negative upstream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Geometry {
    /// Start of the main road [m]. Default −600.
    pub main_start: f64,
    /// End of the main road [m]. Default 300.
    pub main_end: f64,
    /// Vehicle length [m]. Default 5.
    pub vehicle_length: f64,
    /// On-ramp length [m]. Default 250.
    pub ramp_length: f64,
    /// Angle between ramp and main road [deg]. Default 15.
    pub ramp_angle_deg: f64,
    /// Where the junction's internal lanes (SUMO's `:J_0_0` from the ramp, `:J_1_0` on
    /// the main road) begin [m]: main-road vehicles react to the merging vehicle from
    /// the step its front reaches it; the collision rule applies from there. Default
    /// −13.65 (SUMO's network).
    pub junction_start: f64,
    /// Where the junction ends and `main_out` begins [m]: main-road vehicles upstream of
    /// it treat a merging vehicle whose back is still short of it as a junction leader.
    /// Default +1.71 (SUMO's network).
    pub junction_end: f64,
    /// How much shorter SUMO's gap to a merging vehicle on the junction is than the
    /// bumper-to-bumper d_m − vehicle_length − d (SUMO measures it through the lanes'
    /// conflict point) [m]. Default 0.0015827272453 (SUMO's network, fitted to its
    /// reported gaps to 1e-13 m).
    pub junction_gap_offset: f64,
    /// Where the merging vehicle starts [m]. Default −100 (control-zone bottom).
    pub start_d: f64,
    /// Where an episode succeeds [m]. Default +100 (control-zone top).
    pub success_d: f64,
    /// Sensing radius around the merging vehicle [m]. Default 200.
    pub sensing_radius: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Self {
            main_start: -600.0,
            main_end: 300.0,
            vehicle_length: 5.0,
            ramp_length: 250.0,
            ramp_angle_deg: 15.0,
            junction_start: -13.65,
            junction_end: 1.71,
            junction_gap_offset: 0.0015827272453,
            start_d: -100.0,
            success_d: 100.0,
            sensing_radius: 200.0,
        }
    }
}

/// Main-road traffic generation and bookkeeping (docs/MODEL.md §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Traffic {
    /// Main-road speed limit; desired speed = limit × speed factor [m/s]. Default 29.06.
    pub speed_limit: f64,
    /// Vehicle creation rate [1/s] (Bernoulli per step with p = rate·Δt). Default 0.5.
    pub arrival_rate: f64,
    /// Speed-factor normal mean [-]. Default 1.
    pub speed_factor_mean: f64,
    /// Speed-factor normal standard deviation [-]. Default 0.1.
    pub speed_factor_std: f64,
    /// Lower truncation bound of the speed factor (re-drawn below it) [-]. Default 0.85.
    pub speed_factor_min: f64,
    /// Upper truncation bound of the speed factor (re-drawn above it) [-]. Default 1.15.
    pub speed_factor_max: f64,
    /// Decimals the speed factor is rounded to. Default 4.
    pub speed_factor_decimals: u32,
    /// Front-bumper position of inserted vehicles [m]. Default −594.9.
    pub insert_d: f64,
    /// Vehicles whose front passes this are removed [m]. Default 299.9.
    pub remove_d: f64,
    /// Traffic simulated before an environment's first episode [s]. Default 60.
    pub warmup_s: f64,
    /// Traffic-only buffer between two episodes [s]. Default 10.
    pub buffer_s: f64,
    /// Capacity of one environment's main-road vehicle columns (a 900 m jam holds 120). Default 128.
    pub max_vehicles: usize,
    /// Capacity of one environment's queue of created, not yet inserted vehicles
    /// (an arrival finding it full is dropped and counted). Default 64.
    pub max_queue: usize,
}

impl Default for Traffic {
    fn default() -> Self {
        Self {
            speed_limit: 29.06,
            arrival_rate: 0.5,
            speed_factor_mean: 1.0,
            speed_factor_std: 0.1,
            speed_factor_min: 0.85,
            speed_factor_max: 1.15,
            speed_factor_decimals: 4,
            insert_d: -594.9,
            remove_d: 299.9,
            warmup_s: 60.0,
            buffer_s: 10.0,
            max_vehicles: 128,
            max_queue: 64,
        }
    }
}

/// SUMO's IDM parameters (docs/MODEL.md §2; SUMO defaults for `carFollowModel="IDM"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Idm {
    /// Maximum acceleration a [m/s²]. Default 2.6.
    pub accel: f64,
    /// Comfortable deceleration b [m/s²]. Default 4.5.
    pub decel: f64,
    /// Emergency deceleration bound [m/s²]. Default 9.0.
    pub emergency_decel: f64,
    /// Desired time headway T [s]. Default 1.0.
    pub tau: f64,
    /// Minimum gap s0 [m]. Default 2.5.
    pub min_gap: f64,
    /// Acceleration exponent δ [-]. Default 4.
    pub delta: f64,
}

impl Default for Idm {
    fn default() -> Self {
        Self {
            accel: 2.6,
            decel: 4.5,
            emergency_decel: 9.0,
            tau: 1.0,
            min_gap: 2.5,
            delta: 4.0,
        }
    }
}

/// The 2015 Toyota Prius Plug-In control-oriented model (docs/MODEL.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Phev {
    /// Test mass m [kg]. Default 1587.6.
    pub mass: f64,
    /// Aerodynamic drag coefficient C_d [-]. Default 0.25.
    pub c_d: f64,
    /// Frontal area A [m²]. Default 2.60.
    pub area: f64,
    /// Air density ρ [kg/m³]. Default 1.2.
    pub rho: f64,
    /// Constant rolling-resistance coefficient μ [-]. Default 5.32e-3.
    pub mu: f64,
    /// Speed-proportional rolling-resistance coefficient μ₂ [s/m]. Default 4.81e-5.
    pub mu2: f64,
    /// Gravity g [m/s²]. Default 9.81.
    pub g: f64,
    /// Road grade θ [rad]. Default 0.
    pub theta: f64,
    /// Transmission efficiency η_t [-]. Default 0.96.
    pub eta_t: f64,
    /// Motor efficiency η_m [-]. Default 0.90.
    pub eta_m: f64,
    /// Generator efficiency η_g [-]. Default 0.90.
    pub eta_g: f64,
    /// Accessory power P_aux [W]. Default 300.
    pub p_aux: f64,
    /// Fuel-rate slope a₁ [kg/J]. Default 6.315e-8.
    pub a1: f64,
    /// Fuel-rate offset a₂ when the engine runs [kg/s]. Default 0.
    pub a2: f64,
    /// Open-circuit voltage quadratic coefficient b₁ [V]. Default 16.57.
    pub b1: f64,
    /// Open-circuit voltage linear coefficient b₂ [V]. Default 13.87.
    pub b2: f64,
    /// Open-circuit voltage constant b₃ [V]. Default 195.67.
    pub b3: f64,
    /// Internal resistance quadratic coefficient c₁ [Ω]. Default 0.2510.
    pub c1: f64,
    /// Internal resistance linear coefficient c₂ [Ω]. Default −0.3446.
    pub c2: f64,
    /// Internal resistance constant c₃ [Ω]. Default 0.2049.
    pub c3: f64,
    /// Battery capacity Q_max [C]. Default 77 400 (21.5 Ah).
    pub q_max: f64,
    /// Maximum engine power P_eng,max [W]. Default 73 000.
    pub p_eng_max: f64,
    /// Motor-generator own maximum (motoring) P_m,max [W]. Default 60 000.
    pub p_m_max: f64,
    /// Motor-generator own minimum (generating) P_g,min [W]. Default −42 000.
    pub p_g_min: f64,
    /// Battery discharge limit P_b,max [W]. Default 30 000.
    pub p_b_max: f64,
    /// Battery charge limit P_b,min [W]. Default −30 000.
    pub p_b_min: f64,
    /// Friction-brake limit P_brk,min [W]. Default −150 000.
    pub p_brk_min: f64,
    /// Battery efficiency η_b [-]. Default 0.97.
    pub eta_b: f64,
    /// External charger efficiency η_chr [-]. Default 0.86.
    pub eta_chr: f64,
    /// Fuel price k_f [USD/kg]. Default 0.93.
    pub k_f: f64,
    /// Electricity price k_e [USD/kWh]. Default 0.13.
    pub k_e: f64,
    /// Speed floor used in the division P_d/v of the dynamics [m/s]. Default 0.1.
    pub v_floor: f64,
    /// Power limits on the demand (docs/MODEL.md §4). `false` lifts them for
    /// seq-accel only, as the paper's test "without power limits" does: the
    /// demanded acceleration is always achieved (the engine covers any excess
    /// above the motor-generator's range, the friction brake any deficit below
    /// it, both uncapped), and a step whose demand lies outside the real
    /// limits is still flagged `saturated` ("would have saturated"). Default true.
    pub limits: bool,
}

impl Default for Phev {
    fn default() -> Self {
        Self {
            mass: 1587.6,
            c_d: 0.25,
            area: 2.60,
            rho: 1.2,
            mu: 5.32e-3,
            mu2: 4.81e-5,
            g: 9.81,
            theta: 0.0,
            eta_t: 0.96,
            eta_m: 0.90,
            eta_g: 0.90,
            p_aux: 300.0,
            a1: 6.315e-8,
            a2: 0.0,
            b1: 16.57,
            b2: 13.87,
            b3: 195.67,
            c1: 0.2510,
            c2: -0.3446,
            c3: 0.2049,
            q_max: 77_400.0,
            p_eng_max: 73_000.0,
            p_m_max: 60_000.0,
            p_g_min: -42_000.0,
            p_b_max: 30_000.0,
            p_b_min: -30_000.0,
            p_brk_min: -150_000.0,
            eta_b: 0.97,
            eta_chr: 0.86,
            k_f: 0.93,
            k_e: 0.13,
            v_floor: 0.1,
            limits: true,
        }
    }
}

/// Reward weights and constants (docs/MODEL.md §6, paper Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Reward {
    /// Weight of the merge-midway term w_m [-]. Default 0.015.
    pub w_m: f64,
    /// Weight of the follower-braking term w_b [-]. Default 0.015.
    pub w_b: f64,
    /// Weight of the jerk term w_j [-]. Default 0.1.
    pub w_j: f64,
    /// Weight of the energy term w_c [-]. Default 0.005.
    pub w_c: f64,
    /// Maximum allowed speed difference to p1, Δv_max [m/s]. Default 5.
    pub dv_max: f64,
    /// Comfortable jerk j₀ [m/s³]. Default 3.
    pub jerk_comfort: f64,
    /// Normalising acceleration max(|a_min|, a_max) [m/s²]. Default 4.5.
    pub a_norm: f64,
    /// Reward on a stop (v = 0) [-]. Default −1.
    pub r_stop: f64,
    /// Reward on a collision [-]. Default −1.
    pub r_collision: f64,
    /// Reward on success [-]. Default +1.
    pub r_success: f64,
    /// Bumper-to-bumper gap below which the merging vehicle collides [m]. Default 2.5.
    pub collision_gap: f64,
    /// Weight of the near-miss term w_g [-] per neighbour (p1, f1) and step; not in the
    /// paper, 0 turns it off (`src/env/reward.rs`, `docs/DESIGN.md`). Default 0.1.
    pub w_gap: f64,
    /// Gap to p1 or f1 [m] below which the near-miss term starts; it is full at
    /// `collision_gap`. Default 7.5.
    pub gap_margin: f64,
    /// Position d [m] from which the near-miss term applies (gaps of the projection
    /// on the ramp, as the collision rule measures them in the junction). Default −50.
    pub gap_zone_d: f64,
}

impl Default for Reward {
    fn default() -> Self {
        Self {
            w_m: 0.015,
            w_b: 0.015,
            w_j: 0.1,
            w_c: 0.005,
            dv_max: 5.0,
            jerk_comfort: 3.0,
            a_norm: 4.5,
            r_stop: -1.0,
            r_collision: -1.0,
            r_success: 1.0,
            collision_gap: 2.5,
            w_gap: 0.1,
            gap_margin: 7.5,
            gap_zone_d: -50.0,
        }
    }
}

/// Soft Actor-Critic settings (docs/MODEL.md §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sac {
    /// Width of each hidden layer. Default 64.
    pub hidden: usize,
    /// Lower clamp of the actor's log standard deviation. Default −5.
    pub log_std_min: f64,
    /// Upper clamp of the actor's log standard deviation. Default 2.
    pub log_std_max: f64,
    /// Polyak coefficient τ for the target critics. Default 0.005.
    pub tau: f64,
    /// Discount γ. Default 0.99.
    pub gamma: f64,
    /// Adam learning rate (actor, critics, temperature). Default 3e-4.
    pub lr: f64,
    /// Minibatch size. Default 256.
    pub batch_size: usize,
    /// Replay capacity [transitions]. Default 1 000 000.
    pub buffer_size: usize,
    /// Uniform-random environment steps before learning starts. Default 10 000.
    pub learning_starts: usize,
    /// Gradient updates per environment step. Default 1.
    pub updates_per_step: f64,
    /// Initial entropy temperature α. Default 1.
    pub init_alpha: f64,
    /// Target entropy; `nan` means −dim(action). Default nan (auto).
    pub target_entropy: f64,
    /// Input batch normalisation as in the paper ("batch normalization is used
    /// to improve training stability"): an affine-free `BatchNorm1d`
    /// (ε = 1e-5, momentum 0.01, PyTorch's running-statistics rule) over the
    /// observation part of the input of the actor, both critics and both
    /// target critics; the action part of a critic's input is not
    /// normalised. Online networks in their losses use the batch's
    /// statistics; acting, the actor's sampling of a' for the critic target
    /// and the target critics use running statistics (targets copy theirs
    /// from the online critics after every update). No learnable scale or
    /// shift: it would only reparameterise the first dense layer. The running
    /// statistics are checkpoint tensors (`actor.bn.running_mean`, …); see
    /// `batchsim_kernels::batch_norm`. Needs `sac.batch_size` ≥ 2.
    /// Default false.
    pub batch_norm: bool,
    /// Horizon H [updates] of the moving average of the actor's weights that
    /// evaluation and `episode` use (`sac::ema`; not in the paper: it removes
    /// most of the checkpoint-to-checkpoint noise of the final policy).
    /// After update t the average moves by 1 / clamp(t/10, 1, H) toward the
    /// weights; training itself is unchanged. 0 = no average: checkpoints
    /// carry none and evaluation uses the last weights (at evaluation time,
    /// `--set sac.actor_ema_horizon=0` evaluates a checkpoint's last weights).
    /// Default 0: with validated selection (`run.validate_every`) the best
    /// single checkpoint beat the average — on two co-opt runs 1 and 2
    /// collisions in 36 000 test episodes against 5 and 9 for the final
    /// average (100 000) and 12 and 11 for the final last weights.
    pub actor_ema_horizon: f64,
}

impl Default for Sac {
    fn default() -> Self {
        Self {
            hidden: 64,
            log_std_min: -5.0,
            log_std_max: 2.0,
            tau: 0.005,
            gamma: 0.99,
            lr: 3e-4,
            batch_size: 256,
            buffer_size: 1_000_000,
            learning_starts: 10_000,
            updates_per_step: 1.0,
            init_alpha: 1.0,
            target_entropy: f64::NAN,
            batch_norm: false,
            actor_ema_horizon: 0.0,
        }
    }
}

/// Run settings: time step, budget, seeding, episode initial conditions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Run {
    /// Approach trained / evaluated. Default co-opt (`--approach` overrides).
    pub approach: Approach,
    /// Simulation time step Δt [s]. Default 0.1.
    pub dt: f64,
    /// Environment steps of a training run. Default 1 000 000.
    pub steps: u64,
    /// Number of parallel environments. Default 256.
    pub envs: usize,
    /// Run seed; environment i gets the i-th jump of this stream. Default 0.
    pub seed: u64,
    /// Episode length limit (truncation) [s]. Default 30.
    pub episode_s: f64,
    /// Lower bound of the initial merging speed [m/s]. Default 22.35.
    pub init_speed_min: f64,
    /// Upper bound of the initial merging speed [m/s]. Default 26.82.
    pub init_speed_max: f64,
    /// Lower bound of the initial SOC [-]. Default 0.3.
    pub init_soc_min: f64,
    /// Upper bound of the initial SOC [-]. Default 0.9.
    pub init_soc_max: f64,
    /// Environment steps between validations of the policy during training
    /// (`sac::trainer`; SB3's `EvalCallback` with `best_model_save_path`):
    /// the evaluated policy (the actor average when there is one) is run
    /// deterministically on `validate_episodes` episodes of validation
    /// traffic, seed [`validation_seed`]`(run.seed)`, which no test seed
    /// below 2³² can equal; the best one so far — fewest collisions + stops,
    /// then highest mean return — is saved as `best.safetensors`, which
    /// `eval`, sweeps and `reproduce` evaluate. Not in the paper: single
    /// checkpoints 25 000 steps apart differ by an order of magnitude in
    /// collision rate, and the validation count predicts the test count.
    /// 0 = no validation (the last checkpoint is the policy). Default 25 000.
    pub validate_every: u64,
    /// Episodes per validation. Default 12 000 (about the paper's test run).
    pub validate_episodes: u64,
}

pub use crate::rng::validation_seed;

impl Default for Run {
    fn default() -> Self {
        Self {
            approach: Approach::CoOpt,
            dt: 0.1,
            steps: 1_000_000,
            envs: 256,
            seed: 0,
            episode_s: 30.0,
            init_speed_min: 22.35,
            init_speed_max: 26.82,
            init_soc_min: 0.3,
            init_soc_max: 0.9,
            validate_every: 25_000,
            validate_episodes: 12_000,
        }
    }
}

/// The whole effective configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub geometry: Geometry,
    pub traffic: Traffic,
    pub idm: Idm,
    pub phev: Phev,
    pub reward: Reward,
    pub sac: Sac,
    pub run: Run,
}

/// Keys of earlier versions that no longer exist, with what replaced them,
/// so that a config (or a run folder's `config.toml`) written before the
/// change is refused with a message saying what to do.
const REMOVED_KEYS: &[(&str, &str, &str)] = &[(
    "geometry",
    "junction_length",
    "replaced on 2026-12-24 by SUMO's junction span, `geometry.junction_start` \
     (default -13.65) and `geometry.junction_end` (default 1.71) (docs/MODEL.md §1); \
     remove the key (a run folder's config.toml written before then describes the \
     older traffic rule; its policy can be evaluated with the current config)",
)];

fn check_removed_keys(table: &toml::Table, origin: &str) -> Result<()> {
    for (section, key, why) in REMOVED_KEYS {
        let found = table
            .get(*section)
            .and_then(|s| s.as_table())
            .is_some_and(|s| s.contains_key(*key));
        if found {
            return Err(Error::Parse {
                origin: origin.to_string(),
                message: format!("`{section}.{key}` no longer exists: {why}"),
            });
        }
    }
    Ok(())
}

/// The built-in default config shipped in the repository (identical to
/// `Config::default()`).
pub const DEFAULT_TOML: &str = include_str!("../configs/default.toml");
/// The paper's reward exactly: the default with `reward.w_gap = 0`.
pub const PAPER_TOML: &str = include_str!("../configs/paper.toml");

impl Config {
    /// Parse TOML text (a partial file is completed with defaults) and validate.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        Self::from_table(table, origin)
    }

    fn from_table(table: toml::Table, origin: &str) -> Result<Self> {
        Self::from_table_with(table, origin, |_| {})
    }

    fn from_table_with(
        table: toml::Table,
        origin: &str,
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        check_removed_keys(&table, origin)?;
        let mut cfg: Config =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| Error::Parse {
                    origin: origin.to_string(),
                    message: e.to_string(),
                })?;
        edit(&mut cfg);
        cfg.validate()?;
        Ok(cfg)
    }

    /// Assemble a config: defaults, then `file` (if any), then `--set` overrides
    /// of the form `section.key=value` (value in TOML syntax; bare words are strings).
    pub fn load(file: Option<&Path>, sets: &[String]) -> Result<Self> {
        Self::load_with(file, sets, |_| {})
    }

    /// [`Config::load`] with `edit` applied before the one validation (so
    /// that typed options, such as a command's `--approach` or `--envs`,
    /// are checked together with the file and the overrides).
    pub fn load_with(
        file: Option<&Path>,
        sets: &[String],
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        let table: toml::Table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
                text.parse().map_err(|e: toml::de::Error| Error::Parse {
                    origin: path.display().to_string(),
                    message: e.to_string(),
                })?
            }
            None => toml::Table::new(),
        };
        let origin = file.map_or("built-in config".to_string(), |p| p.display().to_string());
        Self::load_table_with(table, &origin, sets, edit)
    }

    /// [`Config::load`] with the file's contents given as a TOML table in
    /// memory (the Python package's `config={...}` dict); `origin` names it
    /// in errors, as the file's path does. Missing keys take the defaults,
    /// then the `--set` overrides apply, then the whole is validated.
    pub fn load_table(table: toml::Table, origin: &str, sets: &[String]) -> Result<Self> {
        Self::load_table_with(table, origin, sets, |_| {})
    }

    /// [`Config::load_table`] with `edit` applied before the validation.
    pub fn load_table_with(
        mut table: toml::Table,
        origin: &str,
        sets: &[String],
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        for set in sets {
            apply_set(&mut table, set)?;
        }
        Self::from_table_with(table, origin, edit)
    }

    /// The effective config as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Target entropy for `approach`: the configured value or −dim(action).
    pub fn target_entropy(&self) -> f64 {
        if self.sac.target_entropy.is_nan() {
            -(self.run.approach.act_dim() as f64)
        } else {
            self.sac.target_entropy
        }
    }

    /// Check every value once; errors name field, value and allowed range.
    pub fn validate(&self) -> Result<()> {
        let g = &self.geometry;
        pos("geometry.vehicle_length", g.vehicle_length)?;
        pos("geometry.ramp_length", g.ramp_length)?;
        range("geometry.ramp_angle_deg", g.ramp_angle_deg, 0.0, 90.0)?;
        range(
            "geometry.junction_start",
            g.junction_start,
            (-g.ramp_length).max(g.main_start),
            0.0,
        )?;
        less(
            "geometry.junction_start",
            g.junction_start,
            "geometry.junction_end",
            g.junction_end,
        )?;
        range("geometry.junction_end", g.junction_end, 0.0, g.main_end)?;
        range(
            "geometry.junction_gap_offset",
            g.junction_gap_offset,
            0.0,
            g.vehicle_length,
        )?;
        pos("geometry.sensing_radius", g.sensing_radius)?;
        less(
            "geometry.main_start",
            g.main_start,
            "geometry.main_end",
            g.main_end,
        )?;
        range(
            "geometry.start_d",
            g.start_d,
            -g.ramp_length,
            g.junction_start,
        )?;
        range("geometry.success_d", g.success_d, 0.0, g.main_end)?;

        let t = &self.traffic;
        pos("traffic.speed_limit", t.speed_limit)?;
        range(
            "traffic.arrival_rate",
            t.arrival_rate * self.run.dt,
            0.0,
            1.0,
        )
        .map_err(|_| {
            Error::invalid(
                "traffic.arrival_rate",
                t.arrival_rate,
                format!("[0, 1/run.dt] = [0, {}] per second", 1.0 / self.run.dt),
            )
        })?;
        pos("traffic.speed_factor_mean", t.speed_factor_mean)?;
        nonneg("traffic.speed_factor_std", t.speed_factor_std)?;
        pos("traffic.speed_factor_min", t.speed_factor_min)?;
        less(
            "traffic.speed_factor_min",
            t.speed_factor_min,
            "traffic.speed_factor_max",
            t.speed_factor_max,
        )?;
        range(
            "traffic.speed_factor_decimals",
            t.speed_factor_decimals as f64,
            0.0,
            12.0,
        )?;
        range("traffic.insert_d", t.insert_d, g.main_start, g.main_end)?;
        range("traffic.remove_d", t.remove_d, g.success_d, g.main_end)?;
        less(
            "traffic.insert_d",
            t.insert_d,
            "traffic.remove_d",
            t.remove_d,
        )?;
        nonneg("traffic.warmup_s", t.warmup_s)?;
        nonneg("traffic.buffer_s", t.buffer_s)?;
        range("traffic.max_vehicles", t.max_vehicles as f64, 4.0, 4096.0)?;
        range("traffic.max_queue", t.max_queue as f64, 1.0, 65536.0)?;

        let i = &self.idm;
        pos("idm.accel", i.accel)?;
        pos("idm.decel", i.decel)?;
        range("idm.emergency_decel", i.emergency_decel, i.decel, 1e3)?;
        nonneg("idm.tau", i.tau)?;
        nonneg("idm.min_gap", i.min_gap)?;
        pos("idm.delta", i.delta)?;

        let p = &self.phev;
        pos("phev.mass", p.mass)?;
        nonneg("phev.c_d", p.c_d)?;
        nonneg("phev.area", p.area)?;
        nonneg("phev.rho", p.rho)?;
        nonneg("phev.mu", p.mu)?;
        nonneg("phev.mu2", p.mu2)?;
        pos("phev.g", p.g)?;
        range("phev.theta", p.theta, -0.5, 0.5)?;
        for (name, v) in [
            ("phev.eta_t", p.eta_t),
            ("phev.eta_m", p.eta_m),
            ("phev.eta_g", p.eta_g),
            ("phev.eta_b", p.eta_b),
            ("phev.eta_chr", p.eta_chr),
        ] {
            range_open_low(name, v, 0.0, 1.0)?;
        }
        nonneg("phev.p_aux", p.p_aux)?;
        nonneg("phev.a1", p.a1)?;
        nonneg("phev.a2", p.a2)?;
        pos("phev.q_max", p.q_max)?;
        pos("phev.p_eng_max", p.p_eng_max)?;
        pos("phev.p_m_max", p.p_m_max)?;
        range("phev.p_g_min", p.p_g_min, f64::MIN, -1e-9)?;
        less("phev.p_b_min", p.p_b_min, "phev.p_b_max", p.p_b_max)?;
        range("phev.p_b_max", p.p_b_max, p.p_aux + 1e-9, f64::MAX)?;
        range("phev.p_b_min", p.p_b_min, f64::MIN, p.p_aux - 1e-9)?;
        range("phev.p_brk_min", p.p_brk_min, f64::MIN, 0.0)?;
        nonneg("phev.k_f", p.k_f)?;
        nonneg("phev.k_e", p.k_e)?;
        pos("phev.v_floor", p.v_floor)?;
        if !p.limits && self.run.approach != Approach::SeqAccel {
            return Err(Error::invalid(
                "phev.limits",
                false,
                format!(
                    "true under {} (lifting the limits is defined for seq-accel only: the other \
                     approaches' actions are mapped onto the limited power ranges)",
                    self.run.approach
                ),
            ));
        }
        // The battery model needs V_oc² − 4 R_b P_b ≥ 0 and R_b > 0 over SOC ∈ [0, 1].
        for k in 0..=100 {
            let soc = k as f64 / 100.0;
            let voc = p.b1 * soc * soc + p.b2 * soc + p.b3;
            let rb = p.c1 * soc * soc + p.c2 * soc + p.c3;
            if rb <= 0.0 || voc <= 0.0 || voc * voc < 4.0 * rb * p.p_b_max {
                return Err(Error::invalid(
                    "phev.b1..b3/c1..c3",
                    format!("SOC {soc}: V_oc {voc:.3} V, R_b {rb:.4} Ω"),
                    "V_oc > 0, R_b > 0 and V_oc² ≥ 4·R_b·P_b,max for every SOC in [0, 1]"
                        .to_string(),
                ));
            }
        }

        let r = &self.reward;
        for (name, v) in [
            ("reward.w_m", r.w_m),
            ("reward.w_b", r.w_b),
            ("reward.w_j", r.w_j),
            ("reward.w_c", r.w_c),
        ] {
            nonneg(name, v)?;
        }
        pos("reward.dv_max", r.dv_max)?;
        nonneg("reward.jerk_comfort", r.jerk_comfort)?;
        pos("reward.a_norm", r.a_norm)?;
        finite("reward.r_stop", r.r_stop)?;
        finite("reward.r_collision", r.r_collision)?;
        finite("reward.r_success", r.r_success)?;
        nonneg("reward.collision_gap", r.collision_gap)?;
        nonneg("reward.w_gap", r.w_gap)?;
        less(
            "reward.collision_gap",
            r.collision_gap,
            "reward.gap_margin",
            r.gap_margin,
        )?;
        finite("reward.gap_zone_d", r.gap_zone_d)?;
        let jmax = (self.idm.accel + self.reward.a_norm) / self.run.dt;
        range("reward.jerk_comfort", r.jerk_comfort, 0.0, jmax - 1e-9)?;

        let s = &self.sac;
        range("sac.hidden", s.hidden as f64, 1.0, 4096.0)?;
        less(
            "sac.log_std_min",
            s.log_std_min,
            "sac.log_std_max",
            s.log_std_max,
        )?;
        range("sac.tau", s.tau, 0.0, 1.0)?;
        range("sac.gamma", s.gamma, 0.0, 1.0)?;
        range_open_low("sac.lr", s.lr, 0.0, 1.0)?;
        range("sac.batch_size", s.batch_size as f64, 1.0, 1e6)?;
        if s.batch_norm && s.batch_size < 2 {
            return Err(Error::invalid(
                "sac.batch_size",
                s.batch_size,
                "≥ 2 with sac.batch_norm = true (batch statistics)".into(),
            ));
        }
        range(
            "sac.buffer_size",
            s.buffer_size as f64,
            s.batch_size as f64,
            1e9,
        )?;
        range("sac.updates_per_step", s.updates_per_step, 0.0, 1e3)?;
        pos("sac.init_alpha", s.init_alpha)?;
        range("sac.actor_ema_horizon", s.actor_ema_horizon, 0.0, 1e12)?;
        if !s.target_entropy.is_nan() {
            finite("sac.target_entropy", s.target_entropy)?;
        }

        let u = &self.run;
        range_open_low("run.dt", u.dt, 0.0, 10.0)?;
        range("run.envs", u.envs as f64, 1.0, 1e7)?;
        pos("run.episode_s", u.episode_s)?;
        range("run.init_speed_min", u.init_speed_min, 0.1, 1e3)?;
        range(
            "run.init_speed_max",
            u.init_speed_max,
            u.init_speed_min,
            1e3,
        )?;
        range("run.init_soc_min", u.init_soc_min, 0.0, 1.0)?;
        range("run.init_soc_max", u.init_soc_max, u.init_soc_min, 1.0)?;
        if u.validate_every > 0 {
            range(
                "run.validate_episodes",
                u.validate_episodes as f64,
                1.0,
                1e9,
            )?;
        }
        Ok(())
    }
}

/// Apply one `section.key=value` override to a raw TOML table.
fn apply_set(table: &mut toml::Table, set: &str) -> Result<()> {
    let bad = |why: &str| Error::Input(format!("--set {set:?}: {why}"));
    let (path, value) = set
        .split_once('=')
        .ok_or_else(|| bad("expected section.key=value"))?;
    let (section, key) = path
        .trim()
        .split_once('.')
        .ok_or_else(|| bad("the key must be section.key, e.g. phev.mass"))?;
    let value = value.trim();
    let parsed: toml::Value = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let entry = table
        .entry(section.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let sec = entry
        .as_table_mut()
        .ok_or_else(|| bad("that section is not a table"))?;
    sec.insert(key.to_string(), parsed);
    Ok(())
}

fn finite(field: &str, v: f64) -> Result<()> {
    range(field, v, f64::MIN, f64::MAX)
}
fn pos(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "> 0".to_string()))
    }
}
fn nonneg(field: &str, v: f64) -> Result<()> {
    range(field, v, 0.0, f64::MAX)
}
fn range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, fmt_range("[", lo, hi)))
    }
}
fn range_open_low(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, fmt_range("(", lo, hi)))
    }
}
fn less(a: &str, va: f64, b: &str, vb: f64) -> Result<()> {
    if va.is_finite() && vb.is_finite() && va < vb {
        Ok(())
    } else {
        Err(Error::invalid(a, va, format!("< {b} = {vb}")))
    }
}
fn fmt_range(open: &str, lo: f64, hi: f64) -> String {
    let f = |x: f64| {
        if x == f64::MAX {
            "∞".to_string()
        } else if x == f64::MIN {
            "−∞".to_string()
        } else {
            format!("{x}")
        }
    };
    format!("{open}{}, {}]", f(lo), f(hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_toml_is_default_and_paper_toml_differs_only_in_the_near_miss_term() {
        let def = Config::default();
        let cfg = Config::from_toml_str(DEFAULT_TOML, "default.toml").unwrap();
        // NaN != NaN: compare the serialised forms.
        assert_eq!(cfg.to_toml(), def.to_toml());
        let paper = Config::from_toml_str(PAPER_TOML, "paper.toml").unwrap();
        assert_eq!(paper.reward.w_gap, 0.0);
        assert!(def.reward.w_gap > 0.0);
        let mut def0 = def.clone();
        def0.reward.w_gap = 0.0;
        assert_eq!(paper.to_toml(), def0.to_toml());
        // And the shipped files hold every key (nothing left to defaults).
        let full: toml::Table = def.to_toml().parse().unwrap();
        for (name, text) in [("default.toml", DEFAULT_TOML), ("paper.toml", PAPER_TOML)] {
            let table: toml::Table = text.parse().unwrap();
            for (sec, v) in &full {
                let file_sec = table[sec].as_table().unwrap();
                for key in v.as_table().unwrap().keys() {
                    assert!(file_sec.contains_key(key), "{name} lacks {sec}.{key}");
                }
            }
        }
    }

    /// Lifting the power limits is defined for seq-accel only.
    #[test]
    fn limits_off_only_under_seq_accel() {
        let sets = |a: &str| {
            vec![
                "phev.limits=false".to_string(),
                format!("run.approach=\"{a}\""),
            ]
        };
        assert!(!Config::load(None, &sets("seq-accel")).unwrap().phev.limits);
        for a in ["co-opt", "seq-power"] {
            let e = Config::load(None, &sets(a)).unwrap_err().to_string();
            assert!(e.contains("phev.limits") && e.contains(a), "{e}");
        }
    }

    #[test]
    fn typo_names_key_and_alternatives() {
        let err = Config::from_toml_str("[phev]\nmasss = 3.0\n", "t").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("masss") && msg.contains("mass"), "{msg}");
    }

    #[test]
    fn out_of_range_names_field_value_and_range() {
        let err = Config::load(None, &["phev.mass=-3".into()]).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("phev.mass") && msg.contains("-3") && msg.contains("> 0"),
            "{msg}"
        );
        let err = Config::load(None, &["phev.p_b_min=40000".into()]).unwrap_err();
        assert!(err.to_string().contains("phev.p_b_min"), "{err}");
        let err = Config::load(None, &["run.dt=0".into()]).unwrap_err();
        assert!(err.to_string().contains("run.dt"), "{err}");
        let err = Config::load(None, &["run.init_soc_max=1.5".into()]).unwrap_err();
        assert!(err.to_string().contains("run.init_soc_max"), "{err}");
    }

    #[test]
    fn set_overrides_and_approach_parse() {
        let cfg = Config::load(
            None,
            &["run.approach=seq-accel".into(), "reward.w_c=0.02".into()],
        )
        .unwrap();
        assert_eq!(cfg.run.approach, Approach::SeqAccel);
        assert_eq!(cfg.reward.w_c, 0.02);
        assert!(Approach::parse("co-optt")
            .unwrap_err()
            .to_string()
            .contains("seq-power"));
        let err = Config::load(None, &["nosuch.key=1".into()]).unwrap_err();
        assert!(err.to_string().contains("nosuch"), "{err}");
    }

    /// A table in memory is a config file's contents: the same config as
    /// the file with the same text, overrides on top, and its errors name
    /// the origin given.
    #[test]
    fn load_table_equals_load_of_the_same_file() {
        let text = "[reward]\nw_c = 0.02\n\n[run]\napproach = \"seq-power\"\n";
        let path = std::env::temp_dir().join(format!("bs-load-table-{}.toml", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let sets = ["reward.w_j=0.3".to_string()];
        let from_file = Config::load(Some(&path), &sets).unwrap();
        std::fs::remove_file(&path).unwrap();
        let table: toml::Table = text.parse().unwrap();
        let from_table = Config::load_table(table, "a dict", &sets).unwrap();
        assert_eq!(from_table.to_toml(), from_file.to_toml());
        assert_eq!(from_table.run.approach, Approach::SeqPower);
        assert_eq!((from_table.reward.w_c, from_table.reward.w_j), (0.02, 0.3));
        let bad: toml::Table = "[phev]\nmasss = 3.0\n".parse().unwrap();
        let msg = Config::load_table(bad, "a dict", &[])
            .unwrap_err()
            .to_string();
        assert!(
            msg.starts_with("a dict: ") && msg.contains("masss"),
            "{msg}"
        );
    }

    #[test]
    fn a_removed_key_says_what_replaced_it() {
        let err = Config::from_toml_str("[geometry]\njunction_length = 15.0\n", "old.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("old.toml: `geometry.junction_length` no longer exists"),
            "{err}"
        );
        assert!(
            err.contains("junction_start") && err.contains("junction_end"),
            "{err}"
        );
        let err = Config::load(None, &["geometry.junction_length=15".into()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("geometry.junction_length` no longer exists"),
            "{err}"
        );
    }

    #[test]
    fn missing_file_names_path() {
        let err = Config::load(Some(Path::new("/no/such/cfg.toml")), &[]).unwrap_err();
        assert!(err.to_string().contains("/no/such/cfg.toml"), "{err}");
    }
}
