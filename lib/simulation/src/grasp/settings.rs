//! What a grasp is simulated with: the physics and closing settings (a
//! recipe's [grasps] table) and which fingers count.

use crate::placement::{DEFAULT_AIM, DEFAULT_STANDOFF};
use activetouch_config::protocol::{GRASPING_FINGERS, POKING_FINGERS};
use serde::{Deserialize, Serialize};

/// Parameters of a grasp (the `[grasps]` table of a recipe holds them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct GraspSettings {
    /// Physics step (seconds); the release used PyBullet's 1/240 s.
    pub dt: f32,
    /// Physics steps of the closing ("5 maximal joint updates"): every
    /// joint is driven at the speed that would take it from open to its upper
    /// limit in this many steps; contacts and the limits stop it.
    pub steps: u32,
    /// Physics steps per joint update (each of duration `dt / substeps`):
    /// smaller steps keep a fast finger from passing through a thin part.
    pub substeps: u32,
    /// Steps after the closing with the motors holding still, so the last
    /// contacts are resolved (without them a fast finger ends up to ~2 mm
    /// inside the object).
    pub settle_steps: u32,
    /// Distance of the middle fingertip sensor's plane from the hull hit
    /// point along its normal (metres), before any back-off.
    pub standoff: f32,
    /// The point of the open hand put over the hit point, as an offset
    /// from the middle fingertip's sensor in the palm's plane (hand frame
    /// y, z; metres).
    pub aim: [f32; 2],
    /// Friction coefficient of the object (and the hand).
    pub friction: f32,
    /// Velocity gain of the joint motors (N·m·s/rad).
    pub motor_gain: f32,
    /// Most torque a joint motor applies (N·m): contacts stop a finger once
    /// they need more.
    pub motor_max_torque: f32,
    /// Distance below which rapier creates speculative contacts (metres).
    pub prediction_distance: f32,
    /// Solver iterations per step (rapier's substeps).
    pub solver_iterations: usize,
    /// When the open hand at the placement would intersect the object (the
    /// Allegro thumb stands in front of the palm), it is backed off along
    /// the hit normal in steps of this size (metres) until it is clear …
    pub backoff_step: f32,
    /// … up to this far (metres); beyond it the hand closes where it is.
    pub max_backoff: f32,
    /// How the fingers close: `kinematic` (the default) or `dynamic`.
    pub closing: Closing,
    /// Kinematic closing: increments of every joint's range (open → upper
    /// limit) the closing is split into; the increment in which a joint's
    /// distal links would first touch the object is refined by bisection.
    pub increments: u32,
    /// Kinematic closing: bisection halvings of the blocked increment
    /// (the contact gap is at most the increment / 2^this).
    pub bisections: u32,
    /// Lightest link mass used by the solver (kg). With the Allegro's real
    /// 10–65 g links the impulse solver let reaction torques push joints up
    /// to 0.5 rad past their limits (150 grasps of procedural objects); at
    /// 0.15 kg the worst excess was 0.07 rad. The grasp is velocity-driven,
    /// so masses only set how hard the fingers press. Measured trade-offs:
    /// `cargo run --release -p activetouch-simulation --example grasp_quality`.
    pub min_link_mass: f32,
}

impl Default for GraspSettings {
    fn default() -> Self {
        Self {
            dt: 1.0 / 240.0,
            steps: 5,
            standoff: DEFAULT_STANDOFF,
            aim: DEFAULT_AIM,
            friction: 0.5,
            substeps: 1,
            settle_steps: 4,
            motor_gain: 100.0,
            motor_max_torque: 0.3,
            prediction_distance: 0.005,
            solver_iterations: 4,
            backoff_step: 0.001,
            max_backoff: 0.04,
            min_link_mass: 0.15,
            closing: Closing::Kinematic,
            increments: 16,
            bisections: 4,
        }
    }
}

/// How a grasp closes the hand ("5 maximal joint updates", appendix A.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Closing {
    /// Every joint moves towards its upper limit in small simultaneous
    /// increments; a joint stops for good when moving it further would put
    /// any link beyond it (towards the fingertip) into the object, so a
    /// finger wraps: its proximal joints stop at their links' contacts,
    /// its distal ones go on until the tip meets the object or the limit.
    /// The limit behaviour of PyBullet's position control with targets far
    /// beyond the limits, which the release used; no dynamics, no joint
    /// limit ever exceeded, hand self-collisions ignored (as PyBullet's
    /// default). The default.
    Kinematic,
    /// Velocity motors in rapier over `steps` physics steps (the first
    /// releases' closing). Its torque-limited motors hardly move the
    /// proximal joints in 5 steps (with nothing in the way the knuckles
    /// stayed within 0.11 rad of open and the thumb's rotation within 0.06
    /// rad, means over 50 grasps), so
    /// the thumb's sensor never touches; kept to reproduce older datasets.
    Dynamic,
}

impl activetouch_config::Validate for GraspSettings {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        // Upper bounds: physical ranges for a hand of 0.1–0.2 m fingers
        // (the release: dt 1/240 s, friction 0.5), and step counts whose
        // 50 × objects grasps still finish (each bound 100–2,000× the
        // default).
        c.within("dt", self.dt, 1e-6, 0.1);
        c.between("steps", self.steps, 1, 10_000);
        c.between("substeps", self.substeps, 1, 1_000);
        c.between("settle_steps", self.settle_steps, 0, 10_000);
        // Beyond 0.1 m from the surface no fingertip of the Allegro reaches it.
        c.within("standoff", self.standoff, 0.0, 0.1);
        c.each_within("aim", &self.aim, -0.5, 0.5);
        c.within("friction", self.friction, 0.0, 10.0);
        c.within("motor_gain", self.motor_gain, 1e-6, 1e6);
        c.within("motor_max_torque", self.motor_max_torque, 1e-6, 1e3);
        c.within("prediction_distance", self.prediction_distance, 0.0, 0.1);
        c.between("solver_iterations", self.solver_iterations, 1, 1_000);
        c.within("backoff_step", self.backoff_step, 1e-6, 0.1);
        c.within("max_backoff", self.max_backoff, 0.0, 1.0);
        c.within("min_link_mass", self.min_link_mass, 1e-6, 100.0);
        c.between("increments", self.increments, 1, 10_000);
        // f32 angles: 24 halvings reach the mantissa's resolution.
        c.between("bisections", self.bisections, 0, 24);
    }
}

/// How the hand touches: which fingers' sensors count (the reconstruction
/// settings `t_p`/`vt_p` poke, `t_g`/`vt_g` grasp).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TouchMode {
    /// The middle finger's sensor only.
    Poking,
    /// All four sensors.
    Grasping,
}

impl TouchMode {
    /// Finger indices whose touches count.
    pub fn fingers(self) -> &'static [usize] {
        match self {
            TouchMode::Poking => &POKING_FINGERS,
            TouchMode::Grasping => &GRASPING_FINGERS,
        }
    }
}
