//! The sections of a config file, one serde struct per model with its
//! documented defaults (docs/MODEL.md §1–§7): the road's geometry, the
//! main-road traffic and its IDM, the PHEV, the reward, SAC and the run.
//! Their values are checked together in `super::validate`.

use super::Approach;
use serde::{Deserialize, Serialize};

/// Road and sensing geometry (docs/MODEL.md §1). Distances `d` are front-bumper
/// distances to the merge point, negative upstream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Geometry {
    /// Start of the main road \[m]. Default −600.
    pub main_start: f64,
    /// End of the main road \[m]. Default 300.
    pub main_end: f64,
    /// Vehicle length \[m]. Default 5.
    pub vehicle_length: f64,
    /// On-ramp length \[m]. Default 250.
    pub ramp_length: f64,
    /// Angle between ramp and main road \[deg]. Default 15.
    pub ramp_angle_deg: f64,
    /// Where the junction's internal lanes (SUMO's `:J_0_0` from the ramp, `:J_1_0` on
    /// the main road) begin \[m]: main-road vehicles react to the merging vehicle from
    /// the step its front reaches it; the collision rule applies from there. Default
    /// −13.65 (SUMO's network).
    pub junction_start: f64,
    /// Where the junction ends and `main_out` begins \[m]: main-road vehicles upstream of
    /// it treat a merging vehicle whose back is still short of it as a junction leader.
    /// Default +1.71 (SUMO's network).
    pub junction_end: f64,
    /// How much shorter SUMO's gap to a merging vehicle on the junction is than the
    /// bumper-to-bumper d_m − vehicle_length − d (SUMO measures it through the lanes'
    /// conflict point) \[m]. Default 0.0015827272453 (SUMO's network, fitted to its
    /// reported gaps to 1e-13 m).
    pub junction_gap_offset: f64,
    /// Where the merging vehicle starts \[m]. Default −100 (control-zone bottom).
    pub start_d: f64,
    /// Where an episode succeeds \[m]. Default +100 (control-zone top).
    pub success_d: f64,
    /// Sensing radius around the merging vehicle \[m]. Default 200.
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
    /// Front-bumper position of inserted vehicles \[m]. Default −594.9.
    pub insert_d: f64,
    /// Vehicles whose front passes this are removed \[m]. Default 299.9.
    pub remove_d: f64,
    /// Traffic simulated before an environment's first episode \[s], at most
    /// 10⁶ steps of `run.dt`. Default 60.
    pub warmup_s: f64,
    /// Traffic-only buffer between two episodes \[s], at most 10⁶ steps of
    /// `run.dt`. Default 10.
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
    /// Desired time headway T \[s]. Default 1.0.
    pub tau: f64,
    /// Minimum gap s0 \[m]. Default 2.5.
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
    /// Test mass m \[kg]. Default 1587.6.
    pub mass: f64,
    /// Aerodynamic drag coefficient C_d [-]. Default 0.25.
    pub c_d: f64,
    /// Frontal area A \[m²]. Default 2.60.
    pub area: f64,
    /// Air density ρ [kg/m³]. Default 1.2.
    pub rho: f64,
    /// Constant rolling-resistance coefficient μ [-]. Default 5.32e-3.
    pub mu: f64,
    /// Speed-proportional rolling-resistance coefficient μ₂ [s/m]. Default 4.81e-5.
    pub mu2: f64,
    /// Gravity g [m/s²]. Default 9.81.
    pub g: f64,
    /// Road grade θ \[rad]. Default 0.
    pub theta: f64,
    /// Transmission efficiency η_t [-]. Default 0.96.
    pub eta_t: f64,
    /// Motor efficiency η_m [-]. Default 0.90.
    pub eta_m: f64,
    /// Generator efficiency η_g [-]. Default 0.90.
    pub eta_g: f64,
    /// Accessory power P_aux \[W]. Default 300.
    pub p_aux: f64,
    /// Fuel-rate slope a₁ [kg/J]. Default 6.315e-8.
    pub a1: f64,
    /// Fuel-rate offset a₂ when the engine runs [kg/s]. Default 0.
    pub a2: f64,
    /// Open-circuit voltage quadratic coefficient b₁ \[V]. Default 16.57.
    pub b1: f64,
    /// Open-circuit voltage linear coefficient b₂ \[V]. Default 13.87.
    pub b2: f64,
    /// Open-circuit voltage constant b₃ \[V]. Default 195.67.
    pub b3: f64,
    /// Internal resistance quadratic coefficient c₁ \[Ω]. Default 0.2510.
    pub c1: f64,
    /// Internal resistance linear coefficient c₂ \[Ω]. Default −0.3446.
    pub c2: f64,
    /// Internal resistance constant c₃ \[Ω]. Default 0.2049.
    pub c3: f64,
    /// Battery capacity Q_max \[C]. Default 77 400 (21.5 Ah).
    pub q_max: f64,
    /// Maximum engine power P_eng,max \[W]. Default 73 000.
    pub p_eng_max: f64,
    /// Motor-generator own maximum (motoring) P_m,max \[W]. Default 60 000.
    pub p_m_max: f64,
    /// Motor-generator own minimum (generating) P_g,min \[W]. Default −42 000.
    pub p_g_min: f64,
    /// Battery discharge limit P_b,max \[W]. Default 30 000.
    pub p_b_max: f64,
    /// Battery charge limit P_b,min \[W]. Default −30 000.
    pub p_b_min: f64,
    /// Friction-brake limit P_brk,min \[W]. Default −150 000.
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
    /// Bumper-to-bumper gap below which the merging vehicle collides \[m]. Default 2.5.
    pub collision_gap: f64,
    /// Weight of the near-miss term w_g [-] per neighbour (p1, f1) and step; not in the
    /// paper, 0 turns it off (`src/env/reward.rs`, `docs/DESIGN.md`). Default 0.1.
    pub w_gap: f64,
    /// Gap to p1 or f1 \[m] below which the near-miss term starts; it is full at
    /// `collision_gap`. Default 7.5.
    pub gap_margin: f64,
    /// Position d \[m] from which the near-miss term applies (gaps of the projection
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
    /// Replay capacity \[transitions]. Default 1 000 000.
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
    /// Horizon H \[updates] of the moving average of the actor's weights that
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
    /// Simulation time step Δt \[s], in [0.001, 10]. Default 0.1.
    pub dt: f64,
    /// Environment steps of a training run. Default 1 000 000.
    pub steps: u64,
    /// Number of parallel environments. Default 256.
    pub envs: usize,
    /// Run seed; environment i gets the i-th jump of this stream. Default 0.
    pub seed: u64,
    /// Episode length limit (truncation) \[s], at most 10⁶ steps of `run.dt`.
    /// Default 30.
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
    /// traffic, seed [`validation_seed`](super::validation_seed)`(run.seed)`, which no test seed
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
