//! The four learning settings of the paper (§4: touch only or vision and
//! touch, poking or grasping) and what each reads.

use serde::{Deserialize, Serialize};

use crate::vision;
use activetouch_config::protocol::{BUDGET, GRASPING_FINGERS, POKING_FINGERS};

/// The four learning settings (`t_p`, `t_g`, `vt_p`, `vt_g` in configs,
/// file names and on the command line).
#[derive(Serialize, Deserialize, clap::ValueEnum, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Setting {
    /// Touch only, poking: the middle finger's touch per action.
    #[value(name = "t_p")]
    TP,
    /// Touch only, grasping: the 4 fingers' touches per action.
    #[value(name = "t_g")]
    TG,
    /// Vision and touch, poking.
    #[value(name = "vt_p")]
    VtP,
    /// Vision and touch, grasping.
    #[value(name = "vt_g")]
    VtG,
}

impl Setting {
    /// The settings in the paper's order (Tables 1 and 2).
    pub const ALL: [Setting; 4] = [Setting::TP, Setting::TG, Setting::VtP, Setting::VtG];

    /// The name in configs, file names, reports and on the command line
    /// (what it serialises as).
    pub fn name(self) -> &'static str {
        match self {
            Setting::TP => "t_p",
            Setting::TG => "t_g",
            Setting::VtP => "vt_p",
            Setting::VtG => "vt_g",
        }
    }

    /// The label in tables and figures ("T_P", "T_G", "VT_P", "VT_G").
    pub fn label(self) -> &'static str {
        match self {
            Setting::TP => "T_P",
            Setting::TG => "T_G",
            Setting::VtP => "VT_P",
            Setting::VtG => "VT_G",
        }
    }

    pub fn uses_vision(self) -> bool {
        matches!(self, Setting::VtP | Setting::VtG)
    }

    /// Fingers read per action: the middle finger when poking, all when
    /// grasping (assets/paper.md §2).
    pub fn fingers(self) -> &'static [usize] {
        match self {
            Setting::TP | Setting::VtP => &POKING_FINGERS,
            Setting::TG | Setting::VtG => &GRASPING_FINGERS,
        }
    }

    /// Touch-chart slots K: 5 actions × fingers per action.
    pub fn slots(self) -> usize {
        BUDGET * self.fingers().len()
    }

    /// Feature width of the GCN input: 50 touch only, 118 with vision.
    pub fn features(self) -> usize {
        if self.uses_vision() {
            vision::FEATURES
        } else {
            50
        }
    }
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
