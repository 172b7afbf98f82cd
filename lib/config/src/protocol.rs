//! The paper's fixed protocol, which no config changes (assets/paper.md §1,
//! §2): the action space, the episode budget and the hand's four touch
//! sensors. Every crate that counts actions or names fingers takes them
//! from here.

/// Actions per object: the points of Deserno's placement on the sphere
/// around it (`activetouch_simulation::actions`), each a grasp.
pub const ACTIONS: usize = 50;

/// Actions per episode (the paper's five grasps or pokes); also the most
/// actions a reconstruction instance takes.
pub const BUDGET: usize = 5;

/// The fingers, in sensor order.
pub const FINGERS: [&str; 4] = ["index", "middle", "ring", "thumb"];

/// The finger whose fingertip is placed at the action's hit point and whose
/// sensor alone is used in the poking settings.
pub const MIDDLE_FINGER: usize = 1;

/// The fingers read per action when poking: the middle finger.
pub const POKING_FINGERS: [usize; 1] = [MIDDLE_FINGER];

/// The fingers read per action when grasping: all four.
pub const GRASPING_FINGERS: [usize; 4] = [0, 1, 2, 3];
