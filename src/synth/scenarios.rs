//! The homecare seed's Table 1 as data: each activity's scenarios, and for
//! each the objects it uses ("always" or "sometimes"), where it puts them
//! relative to the face ([`Place`]), and the classes that may lie idle aside.
//! What draws scenes from it is `homecare.rs`.

/// A box in the person's frame: forward (towards the camera), lateral, down.
#[derive(Debug, Clone, Copy)]
pub(super) struct Place {
    pub(super) forward: (f32, f32),
    pub(super) lateral: (f32, f32),
    pub(super) down: (f32, f32),
    /// Mirror the lateral offset to either side at random.
    pub(super) either_side: bool,
}

pub(super) const fn place(
    forward: (f32, f32),
    lateral: (f32, f32),
    down: (f32, f32),
    either_side: bool,
) -> Place {
    Place {
        forward,
        lateral,
        down,
        either_side,
    }
}

/// Pushed aside on the table: present, not in use.
pub(super) const ASIDE: Place = place((0.25, 0.70), (0.45, 0.80), (0.35, 0.50), true);

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Use {
    Always,
    Sometimes,
}

pub(super) struct Scenario {
    pub(super) activity: &'static str,
    pub(super) objects: &'static [(&'static str, Use, Place)],
}

const FOOD_CLOSE: Place = place((0.25, 0.40), (-0.20, 0.20), (0.30, 0.45), false);

pub(super) const SCENARIOS: [Scenario; 8] = [
    Scenario {
        activity: "working",
        // scenario A
        objects: &[
            (
                "laptop",
                Use::Always,
                place((0.40, 0.60), (-0.10, 0.10), (0.25, 0.40), false),
            ),
            (
                "tvmonitor",
                Use::Sometimes,
                place((0.70, 1.00), (-0.25, 0.25), (-0.05, 0.15), false),
            ),
            (
                "keyboard",
                Use::Sometimes,
                place((0.30, 0.45), (-0.10, 0.10), (0.38, 0.48), false),
            ),
            (
                "mouse",
                Use::Sometimes,
                place((0.30, 0.45), (0.20, 0.35), (0.40, 0.50), false),
            ),
            (
                "book",
                Use::Sometimes,
                place((0.30, 0.50), (0.30, 0.50), (0.38, 0.50), true),
            ),
        ],
    },
    Scenario {
        activity: "working",
        // scenario B
        objects: &[
            (
                "laptop",
                Use::Always,
                place((0.40, 0.60), (-0.25, 0.25), (0.25, 0.40), false),
            ),
            (
                "tvmonitor",
                Use::Always,
                place((0.70, 1.00), (-0.25, 0.25), (-0.05, 0.15), false),
            ),
            (
                "keyboard",
                Use::Always,
                place((0.30, 0.45), (-0.10, 0.10), (0.38, 0.48), false),
            ),
            (
                "mouse",
                Use::Always,
                place((0.30, 0.45), (0.20, 0.35), (0.40, 0.50), false),
            ),
            (
                "book",
                Use::Sometimes,
                place((0.30, 0.50), (0.30, 0.50), (0.38, 0.50), true),
            ),
        ],
    },
    Scenario {
        activity: "eating",
        // scenario A
        objects: &[
            (
                "laptop",
                Use::Sometimes,
                place((0.60, 0.85), (-0.20, 0.20), (0.25, 0.40), false),
            ),
            (
                "tvmonitor",
                Use::Sometimes,
                place((1.20, 2.00), (-0.40, 0.40), (-0.10, 0.20), false),
            ),
            ("book", Use::Sometimes, ASIDE),
            ("salad", Use::Always, FOOD_CLOSE),
            ("sandwich", Use::Sometimes, FOOD_CLOSE),
            ("soup", Use::Sometimes, FOOD_CLOSE),
        ],
    },
    Scenario {
        activity: "eating",
        // scenario B
        objects: &[
            (
                "laptop",
                Use::Sometimes,
                place((0.60, 0.85), (-0.20, 0.20), (0.25, 0.40), false),
            ),
            (
                "tvmonitor",
                Use::Sometimes,
                place((1.20, 2.00), (-0.40, 0.40), (-0.10, 0.20), false),
            ),
            ("book", Use::Sometimes, ASIDE),
            ("salad", Use::Always, FOOD_CLOSE),
            ("sandwich", Use::Always, FOOD_CLOSE),
            ("soup", Use::Always, FOOD_CLOSE),
        ],
    },
    Scenario {
        activity: "reading",
        // scenario A
        objects: &[
            (
                "book",
                Use::Always,
                place((0.22, 0.35), (-0.10, 0.10), (0.12, 0.28), false),
            ),
            (
                "soup",
                Use::Sometimes,
                place((0.30, 0.55), (0.30, 0.55), (0.35, 0.48), true),
            ),
        ],
    },
    Scenario {
        activity: "reading",
        // scenario B
        objects: &[
            (
                "laptop",
                Use::Always,
                place((0.45, 0.70), (0.35, 0.60), (0.38, 0.48), true),
            ),
            (
                "keyboard",
                Use::Sometimes,
                place((0.40, 0.60), (0.25, 0.50), (0.40, 0.50), true),
            ),
            (
                "mouse",
                Use::Sometimes,
                place((0.40, 0.60), (0.40, 0.70), (0.40, 0.50), true),
            ),
            (
                "book",
                Use::Always,
                place((0.22, 0.35), (-0.10, 0.10), (0.12, 0.28), false),
            ),
        ],
    },
    // Not in the paper's Table 1: the activity its demo teaches afterwards. A book
    // open flat on the desk beside the laptop (reading holds it up, working keeps
    // it aside), `--activities` adds it.
    Scenario {
        activity: "studying",
        // scenario A
        objects: &[
            (
                "book",
                Use::Always,
                place((0.30, 0.45), (-0.12, 0.12), (0.32, 0.45), false),
            ),
            (
                "laptop",
                Use::Sometimes,
                place((0.50, 0.70), (-0.20, 0.20), (0.25, 0.40), false),
            ),
            (
                "keyboard",
                Use::Sometimes,
                place((0.35, 0.50), (0.15, 0.30), (0.40, 0.50), true),
            ),
        ],
    },
    Scenario {
        activity: "studying",
        // scenario B
        objects: &[
            (
                "book",
                Use::Always,
                place((0.30, 0.45), (0.10, 0.25), (0.32, 0.45), true),
            ),
            (
                "laptop",
                Use::Always,
                place((0.45, 0.65), (-0.15, 0.15), (0.25, 0.40), false),
            ),
            (
                "mouse",
                Use::Sometimes,
                place((0.30, 0.45), (0.20, 0.35), (0.40, 0.50), false),
            ),
        ],
    },
];

/// The activities of the paper's Table 1 (the default of `hoi synth homecare`).
pub const TABLE_ONE: [&str; 3] = ["eating", "reading", "working"];

/// Every class of Table 1; each one a scene does not use may lie idle aside.
pub(super) const OBJECTS: [&str; 8] = [
    "laptop",
    "tvmonitor",
    "keyboard",
    "mouse",
    "book",
    "salad",
    "sandwich",
    "soup",
];
