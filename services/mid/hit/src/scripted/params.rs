//! Typed parameters of the scripted skills: one flat struct per script ([`PushParams`],
//! [`PickParams`], [`PlaceParams`]) with exactly the keys that script reads and their defaults. A
//! skill's `params = { … }` is deserialized into its script's struct when the pipeline is loaded
//! (`deny_unknown_fields`), so an unknown or misspelled key is a load-time error naming the key and
//! the skill, listing the keys the script takes.
//!
//! Keys every script reads are declared once (`with_common!`), the walking keys of pick and place
//! once (`with_walk!`); [`Common`] and [`Walk`] are the views the shared planning code takes.

use serde::de::value::{Error as DeError, MapDeserializer};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::collections::BTreeMap;

/// One flat parameter struct: every field an f64 key with its default, the struct refusing keys it
/// does not declare.
macro_rules! script_params {
    ($(#[doc = $doc:literal])* $name:ident { $($(#[doc = $fdoc:literal])* $field:ident: $default:expr,)* }) => {
        $(#[doc = $doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $($(#[doc = $fdoc])* pub $field: f64,)*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $($field: $default,)* }
            }
        }

        impl $name {
            /// Every key with its default, in declaration order.
            pub const KEYS: &'static [(&'static str, f64)] = &[$((stringify!($field), $default),)*];
        }
    };
}

/// Adds the keys every script reads to a `script_params!` declaration.
macro_rules! with_common {
    ($m:ident! { $(#[doc = $doc:literal])* $name:ident { $($rest:tt)* } }) => {
        $m! {
            $(#[doc = $doc])*
            $name {
                /// Hand capsule radius: palm point to the touched face, m.
                palm_radius_m: 0.05,
                /// Palm speed of free moves, m/s (a move takes at least `min_move_s`).
                hand_speed_m_s: 0.15,
                /// Shortest free move, s.
                min_move_s: 1.5,
                /// Ready pose of the palms, pelvis frame: forward, m.
                ready_x_m: 0.18,
                /// Ready pose: |lateral|, m (narrow: the palms pass beside a pushed-aside obstacle).
                ready_y_m: 0.20,
                /// Ready pose: up, m (above the pelvis; table A's top is ~0.02 m above it): high enough to pass
                /// over the obstacle and the bag while the gait sways.
                ready_z_m: 0.20,
                /// Integral gain (1/s) of the palm offset correction: the IK target is the planned palm target
                /// plus the integrated error planned − measured (FK of the measured q), which takes out gravity
                /// sag and arm-PD offsets.
                palm_ki: 1.5,
                /// Largest offset correction per axis, m.
                palm_bias_max_m: 0.08,
                /// IK weight of a fixed hand orientation target (m per rad; 0: position only) before the grip:
                /// the hand (wrist_yaw_link) aligned with the pelvis frame.
                hand_orient_weight_m_rad: 0.0,
                /// IK weight (m per rad; 0: off, the default: it made the bag tilt more) of holding each hand's
                /// orientation at the moment the grip closes, from then on.
                grip_orient_weight_m_rad: 0.0,
                /// Time constant of the low-pass pelvis pose the walking command uses, s (the gait sways it ±5–10 cm).
                walk_filter_s: 0.5,
                /// Standing still (after walking, before a stroke) before the arms start, s.
                settle_s: 0.6,
                /// The palms come down from this far above their grasp (or stroke) point, m.
                approach_dz_m: 0.08,
                $($rest)*
            }
        }
    };
}

/// Adds the walking keys (pick and place) to a `with_common!` declaration.
macro_rules! with_walk {
    ($m:ident! { $(#[doc = $doc:literal])* $name:ident { $($rest:tt)* } }) => {
        with_common! {
            $m! {
                $(#[doc = $doc])*
                $name {
                    /// Position gain of the walking command, 1/s.
                    walk_gain: 1.5,
                    /// Heading gain, 1/s.
                    walk_yaw_gain: 1.5,
                    /// |vx| limit, m/s (the policy's trained range is 1.0).
                    walk_max_vx_m_s: 0.15,
                    /// |vy| limit, m/s.
                    walk_max_vy_m_s: 0.1,
                    /// |yaw rate| limit, rad/s.
                    walk_max_yaw_rad_s: 0.3,
                    /// Smallest commanded speed while not yet in tolerance, m/s (the policy stands below 0.01).
                    walk_min_speed_m_s: 0.06,
                    /// Stance reached: position error, m.
                    walk_tol_m: 0.03,
                    /// Stance reached: heading error, rad.
                    walk_tol_rad: 0.08,
                    /// Give up walking after this and go on from where the robot is, s.
                    walk_timeout_s: 10.0,
                    $($rest)*
                }
            }
        }
    };
}

with_common! {
    script_params! {
        /// `script = "push"`: two strokes sweep the obstacle sideways along table A.
        PushParams {
            /// The left palm's first stroke ends here, pelvis y, m (at −0.05 the left arm's IK switched branch
            /// and the arm stayed 9 cm off its targets through the next skills).
            push1_palm_y_m: 0.0,
            /// The right palm's strokes end at pelvis y ≥ this, m (its reach to the side).
            push2_palm_min_y_m: -0.36,
            /// The right palm's stroke ends with the obstacle's centre this far to the bag's right (world y), m:
            /// clear of the right forearm when pick reaches for the bag.
            push_clear_m: 0.42,
            /// Palm this far behind the obstacle's centre (world +x), m: > 0 pushes it a little away from table
            /// A's front edge.
            push_dx_m: 0.0,
            /// Each stroke also moves this far along world +x, m (> 0: away from table A's front edge, which the
            /// obstacle starts 2 cm from).
            push_sweep_dx_m: 0.0,
            /// Gap between palm and obstacle before the sweep, m.
            push_gap_m: 0.03,
            /// Palm height relative to the obstacle centre, m.
            push_dz_m: 0.0,
            /// Sweep speed, m/s.
            push_speed_m_s: 0.12,
            /// One more right stroke when the obstacle ends farther than this short of `push_clear_m`, m.
            push_retry_m: 0.04,
        }
    }
}

with_walk! {
    script_params! {
        /// `script = "pick"`: walk to the bag, squeeze it between both palms and lift it.
        PickParams {
            /// Pelvis → bag centre along the bag's x, m (with the bag at x 0.52 the pelvis stands 0.06 m behind
            /// table A's front edge; 0.37 walked freely but the bag, held farther out, fell in place's turn).
            standoff_m: 0.34,
            /// Palm offset from the bag centre along the bag's x, m.
            grasp_dx_m: 0.0,
            /// Palm offset from the bag centre, up, m.
            grasp_dz_m: 0.01,
            /// Gap between palm and face when open, m.
            open_m: 0.03,
            /// Palm target this far inside each side face, m.
            squeeze_m: 0.05,
            /// Closing time, s.
            squeeze_s: 1.0,
            /// Wait after closing before lifting, s.
            grip_settle_s: 0.5,
            /// Lift height, m.
            lift_m: 0.10,
            /// Lifting time, s.
            lift_s: 1.5,
        }
    }
}

with_walk! {
    script_params! {
        /// `script = "place"`: carry the held bag around to table B (a turn in place), lower it, open, retract.
        PlaceParams {
            /// Without a gripping skill before: palm offset from the bag centre along the bag's x, m.
            grasp_dx_m: 0.0,
            /// Without a gripping skill before: palm offset from the bag centre, up, m.
            grasp_dz_m: 0.01,
            /// Palm target this far inside each side face (without a gripping skill before; and the release
            /// opens by it), m.
            squeeze_m: 0.05,
            /// Palms this far toward the body (pelvis x) from pick's grip before turning, m.
            carry_dx_m: -0.04,
            /// And this far up, m.
            carry_raise_m: 0.03,
            /// And this far further inward each (more squeeze while carried), m.
            carry_squeeze_m: 0.0,
            /// Time of that move, s.
            carry_s: 1.5,
            /// Turn left in place by this much, rad (table B stands behind the robot's left, facing it after the turn).
            turn_rad: 2.356,
            /// The bag's footprint this far in from every edge of table B's top, m.
            place_inset_m: 0.04,
            /// The arms move the bag at most this far (horizontally) to get it over table B, m.
            place_reach_m: 0.12,
            /// Time of that move, s.
            reach_s: 1.5,
            /// Bag bottom this far above table B's top when released, m.
            place_clear_m: 0.015,
            /// Lowering time, s.
            lower_s: 1.5,
            /// Gap between palm and bag face after opening, m (wider than pick's open_m: the bag may stand
            /// turned against the palms).
            release_open_m: 0.06,
            /// Opening time, s.
            release_s: 1.0,
            /// Palms retract to the ready pose but this far forward (pelvis x), m.
            retract_x_m: 0.10,
            /// Retract time, s.
            retract_s: 1.5,
        }
    }
}

/// The keys every script reads, as the shared planning code takes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Common {
    /// Hand capsule radius, m.
    pub palm_radius_m: f64,
    /// Palm speed of free moves, m/s.
    pub hand_speed_m_s: f64,
    /// Shortest free move, s.
    pub min_move_s: f64,
    /// Ready pose, pelvis frame: forward, m.
    pub ready_x_m: f64,
    /// Ready pose: |lateral|, m.
    pub ready_y_m: f64,
    /// Ready pose: up, m.
    pub ready_z_m: f64,
    /// Palm offset correction gain, 1/s.
    pub palm_ki: f64,
    /// Largest offset correction per axis, m.
    pub palm_bias_max_m: f64,
    /// Fixed hand orientation IK weight, m/rad.
    pub hand_orient_weight_m_rad: f64,
    /// Held grip orientation IK weight, m/rad.
    pub grip_orient_weight_m_rad: f64,
    /// Pelvis low-pass time constant, s.
    pub walk_filter_s: f64,
    /// Settle time, s.
    pub settle_s: f64,
    /// Approach height, m.
    pub approach_dz_m: f64,
}

/// The walking keys (pick and place).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Walk {
    /// Position gain, 1/s.
    pub walk_gain: f64,
    /// Heading gain, 1/s.
    pub walk_yaw_gain: f64,
    /// |vx| limit, m/s.
    pub walk_max_vx_m_s: f64,
    /// |vy| limit, m/s.
    pub walk_max_vy_m_s: f64,
    /// |yaw rate| limit, rad/s.
    pub walk_max_yaw_rad_s: f64,
    /// Smallest commanded speed while not in tolerance, m/s.
    pub walk_min_speed_m_s: f64,
    /// Position tolerance, m.
    pub walk_tol_m: f64,
    /// Heading tolerance, rad.
    pub walk_tol_rad: f64,
    /// Walking timeout, s.
    pub walk_timeout_s: f64,
}

macro_rules! common_of {
    ($($t:ty),*) => {$(
        impl From<&$t> for Common {
            fn from(p: &$t) -> Self {
                Self {
                    palm_radius_m: p.palm_radius_m,
                    hand_speed_m_s: p.hand_speed_m_s,
                    min_move_s: p.min_move_s,
                    ready_x_m: p.ready_x_m,
                    ready_y_m: p.ready_y_m,
                    ready_z_m: p.ready_z_m,
                    palm_ki: p.palm_ki,
                    palm_bias_max_m: p.palm_bias_max_m,
                    hand_orient_weight_m_rad: p.hand_orient_weight_m_rad,
                    grip_orient_weight_m_rad: p.grip_orient_weight_m_rad,
                    walk_filter_s: p.walk_filter_s,
                    settle_s: p.settle_s,
                    approach_dz_m: p.approach_dz_m,
                }
            }
        }
    )*};
}
common_of!(PushParams, PickParams, PlaceParams);

macro_rules! walk_of {
    ($($t:ty),*) => {$(
        impl From<&$t> for Walk {
            fn from(p: &$t) -> Self {
                Self {
                    walk_gain: p.walk_gain,
                    walk_yaw_gain: p.walk_yaw_gain,
                    walk_max_vx_m_s: p.walk_max_vx_m_s,
                    walk_max_vy_m_s: p.walk_max_vy_m_s,
                    walk_max_yaw_rad_s: p.walk_max_yaw_rad_s,
                    walk_min_speed_m_s: p.walk_min_speed_m_s,
                    walk_tol_m: p.walk_tol_m,
                    walk_tol_rad: p.walk_tol_rad,
                    walk_timeout_s: p.walk_timeout_s,
                }
            }
        }
    )*};
}
walk_of!(PickParams, PlaceParams);

/// Why a skill's `params` were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// A key the script does not take (serde's message names it and lists the keys it takes).
    #[error("skill '{skill}' (script {script}): params: {message}")]
    Key {
        /// Skill name from the pipeline.
        skill: String,
        /// Script.
        script: &'static str,
        /// What serde found wrong.
        message: String,
    },
    /// A value that is not a finite number.
    #[error("skill '{skill}' (script {script}): parameter '{key}' = {value} is not finite")]
    NotFinite {
        /// Skill name.
        skill: String,
        /// Script.
        script: &'static str,
        /// Key.
        key: String,
        /// Value.
        value: f64,
    },
}

/// Deserializes `over` (a skill's `params`) into `P`, the struct of script `script`: defaults for
/// what is not given, an error naming the skill and the key for an unknown key or a non-finite value.
pub fn parse<P: DeserializeOwned>(skill: &str, script: &'static str, over: &BTreeMap<String, f64>) -> Result<P, ParamsError> {
    if let Some((k, v)) = over.iter().find(|(_, v)| !v.is_finite()) {
        return Err(ParamsError::NotFinite { skill: skill.into(), script, key: k.clone(), value: *v });
    }
    let de: MapDeserializer<'_, _, DeError> = MapDeserializer::new(over.iter().map(|(k, v)| (k.as_str(), *v)));
    P::deserialize(de).map_err(|e| ParamsError::Key { skill: skill.into(), script, message: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(kv: &[(&str, f64)]) -> BTreeMap<String, f64> {
        kv.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }

    #[test]
    fn a_misspelled_key_fails_at_load_naming_the_key_and_the_skill() {
        let e = parse::<PickParams>("my_pick", "pick", &map(&[("squeeze_m", 0.04), ("squeze_s", 2.0)])).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, ParamsError::Key { .. }), "{e:?}");
        assert!(m.contains("'my_pick'") && m.contains("script pick") && m.contains("squeze_s"), "{m}");
        assert!(m.contains("squeeze_s"), "the message lists the keys pick takes: {m}");
    }

    #[test]
    fn a_key_of_another_script_is_refused() {
        // push_clear_m is push's; pick does not read it.
        let e = parse::<PickParams>("pick", "pick", &map(&[("push_clear_m", 0.4)])).unwrap_err().to_string();
        assert!(e.contains("push_clear_m") && e.contains("'pick'"), "{e}");
        // walk_gain is pick's and place's; push never walks.
        let e = parse::<PushParams>("push", "push", &map(&[("walk_gain", 1.0)])).unwrap_err().to_string();
        assert!(e.contains("walk_gain"), "{e}");
    }

    #[test]
    fn given_keys_override_and_the_rest_keep_todays_defaults() {
        let p = parse::<PlaceParams>("place", "place", &map(&[("turn_rad", 1.5), ("walk_timeout_s", 4.0)])).unwrap();
        assert_eq!(p.turn_rad, 1.5);
        assert_eq!(p.walk_timeout_s, 4.0);
        assert_eq!(p, PlaceParams { turn_rad: 1.5, walk_timeout_s: 4.0, ..PlaceParams::default() });
        let d = PickParams::default();
        assert_eq!((d.standoff_m, d.squeeze_m, d.palm_ki, d.walk_max_vx_m_s, d.settle_s), (0.34, 0.05, 1.5, 0.15, 0.6));
        let d = PushParams::default();
        assert_eq!((d.push_clear_m, d.push2_palm_min_y_m, d.approach_dz_m), (0.42, -0.36, 0.08));
    }

    #[test]
    fn a_non_finite_value_is_refused_by_name() {
        let e = parse::<PushParams>("push", "push", &map(&[("push_gap_m", f64::NAN)])).unwrap_err().to_string();
        assert!(e.contains("push_gap_m") && e.contains("not finite"), "{e}");
    }

    /// Every key of the former single table (54), each read by the scripts that use it.
    #[test]
    fn the_scripts_take_exactly_the_keys_they_read() {
        let keys = |k: &[(&'static str, f64)]| k.iter().map(|(n, _)| *n).collect::<std::collections::BTreeSet<_>>();
        let (push, pick, place) = (keys(PushParams::KEYS), keys(PickParams::KEYS), keys(PlaceParams::KEYS));
        assert_eq!((push.len(), pick.len(), place.len()), (22, 31, 39));
        let all: std::collections::BTreeSet<_> = push.iter().chain(&pick).chain(&place).collect();
        assert_eq!(all.len(), 54);
        assert!(pick.contains("walk_gain") && place.contains("walk_gain") && !push.contains("walk_gain"));
        assert!(place.contains("squeeze_m") && !push.contains("squeeze_m"));
    }
}
