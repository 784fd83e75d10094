//! The flowchart's states by name, the one declaration of its transitions
//! ([`flowchart!`], invoked once in `states.rs`), and its Mermaid form.

use std::fmt;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// A state of the mission, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateId {
    Init,
    Navigate,
    Reconstruct,
    PlanLaunch,
    Reposition,
    PickUp,
    ExecuteLaunch,
    Release,
    ConfirmHover,
    Scout,
    Done,
    Aborted,
}

impl StateId {
    pub const ALL: [StateId; 12] = [
        StateId::Init,
        StateId::Navigate,
        StateId::Reconstruct,
        StateId::PlanLaunch,
        StateId::Reposition,
        StateId::PickUp,
        StateId::ExecuteLaunch,
        StateId::Release,
        StateId::ConfirmHover,
        StateId::Scout,
        StateId::Done,
        StateId::Aborted,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StateId::Init => "Init",
            StateId::Navigate => "Navigate",
            StateId::Reconstruct => "Reconstruct",
            StateId::PlanLaunch => "PlanLaunch",
            StateId::Reposition => "Reposition",
            StateId::PickUp => "PickUp",
            StateId::ExecuteLaunch => "ExecuteLaunch",
            StateId::Release => "Release",
            StateId::ConfirmHover => "ConfirmHover",
            StateId::Scout => "Scout",
            StateId::Done => "Done",
            StateId::Aborted => "Aborted",
        }
    }

    /// The state named `name` (`"PickUp"`), if any.
    pub fn named(name: &str) -> Option<StateId> {
        StateId::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, StateId::Done | StateId::Aborted)
    }
}

impl fmt::Display for StateId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Declares the flowchart once: for each state, the type of its `run`'s
/// result, an enum with one variant per allowed successor holding that
/// successor's state value, and the table [`super::states::TRANSITIONS`]
/// that the diagram and the tests read. A transition not declared here
/// does not compile.
macro_rules! flowchart {
    ($( $from:ident -> $next:ident { $($to:ident),+ $(,)? } )*) => {
        $(
            #[doc = concat!("Where `", stringify!($from), "` may go.")]
            #[derive(Debug)]
            // A state's data moves once per transition: boxing it buys nothing.
            #[allow(clippy::large_enum_variant)]
            pub enum $next {
                $( $to($to), )+
            }

            impl $next {
                pub fn id(&self) -> StateId {
                    match self {
                        $( $next::$to(_) => StateId::$to, )+
                    }
                }
            }

            impl From<$next> for Stage {
                fn from(next: $next) -> Stage {
                    match next {
                        $( $next::$to(s) => Stage::$to(s), )+
                    }
                }
            }
        )*

        /// Every state's allowed successors, in declaration order.
        pub const TRANSITIONS: &[(StateId, &[StateId])] = &[
            $( (StateId::$from, &[ $( StateId::$to ),+ ]), )*
        ];
    };
}
pub(crate) use flowchart;

/// The sub-steps shown inside a composite state.
pub fn substeps(state: StateId) -> &'static [&'static str] {
    match state {
        StateId::Init => &["Connect", "Preflight"],
        StateId::Reconstruct => &["PlanViews", "MoveToView", "Capture", "Integrate"],
        StateId::Reposition => &["SearchPoses", "Drive"],
        StateId::PickUp => &["ConfirmPickUp", "Approach", "Grasp", "Verify", "Lift"],
        StateId::ExecuteLaunch => &["CheckPath", "Carry", "LastLook", "FinalLeg"],
        StateId::Release => &["ConfirmRelease", "Takeoff", "Open"],
        StateId::Scout => &["Fly", "Land", "Retract"],
        _ => &[],
    }
}

/// Sub-step edges off the straight line of [`substeps`]: from, to, why.
pub fn substep_branches(state: StateId) -> &'static [(&'static str, &'static str, &'static str)] {
    match state {
        StateId::ExecuteLaunch => &[
            ("LastLook", "Replan", "way blocked"),
            ("Replan", "Carry", "a new launch"),
        ],
        _ => &[],
    }
}

/// The flowchart as a Mermaid state diagram. Every non-terminal state may
/// also abort (operator, timeout, device fault) into the abort ladder.
pub fn mermaid(transitions: &[(StateId, &[StateId])]) -> String {
    let mut out = String::from("stateDiagram-v2\n    [*] --> Init\n");
    // Each `writeln!` below writes to a `String`, which cannot fail.
    for (from, tos) in transitions {
        let steps = substeps(*from);
        if !steps.is_empty() {
            let _ = writeln!(out, "    state {from} {{");
            let _ = writeln!(out, "        [*] --> {}", steps[0]);
            for pair in steps.windows(2) {
                let _ = writeln!(out, "        {} --> {}", pair[0], pair[1]);
            }
            for (a, b, why) in substep_branches(*from) {
                let _ = writeln!(out, "        {a} --> {b}: {why}");
            }
            let _ = writeln!(out, "    }}");
        }
        for to in *tos {
            let _ = writeln!(out, "    {from} --> {to}");
        }
        if !tos.contains(&StateId::Aborted) {
            let _ = writeln!(out, "    {from} --> Aborted: abort");
        }
    }
    out.push_str("    Done --> [*]\n    Aborted --> [*]\n");
    out
}
