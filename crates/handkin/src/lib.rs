//! handkin: a subject-specific kinematic model of the human hand from skin markers.
//!
//! This crate holds everything that knows about hands and trials: reading a
//! trial's markers into the estimators' input ([`trial`]), fitting one joint
//! from a file ([`joint`]), and the simulator of known joints ([`sim`]).
//! A trial is prepared as it is read ([`prepare`]): cut to a range of frames
//! ([`select`]), its ghost samples and swapped labels dropped ([`faults`]),
//! its gaps filled ([`gapfill`]) and low-pass filtered without lag
//! ([`filter`]).
//! The estimators themselves live in [`handkin_fit`], the file readers in
//! [`handkin_io`].
//!
//! # Conventions
//! Millimetres and radians inside; degrees only at the edges, in names that
//! say so. Frames are 0-based indices into the trial. Missing samples are
//! `None`, never zeros.

#![deny(missing_docs)]

pub mod accuracy;
pub mod angles;
pub mod calibrate;
pub mod chain_angles;
pub mod commands;
pub mod coverage;
mod error;
pub mod experiments;
pub mod faults;
pub mod filter;
pub mod gapfill;
pub mod gate;
pub mod joint;
pub mod model;
pub mod pose;
pub mod prepare;
pub mod protocol;
pub mod repeatability;
pub mod report;
pub mod seed;
pub mod select;
pub mod sim;
pub mod trial;
pub mod uncertainty;
pub mod virtual_hand;
pub mod zero;

pub use error::{Error, ErrorKind};

pub use handkin_fit as fit;

/// A sample the preparation steps (filter, gap filler, fault check) may
/// use: present, with three finite coordinates.
pub(crate) fn usable_sample(p: &Option<nalgebra::Point3<f64>>) -> bool {
    p.is_some_and(|p| p.iter().all(|v| v.is_finite()))
}

/// Each warning once, in the order first given: warnings travel with the
/// results, and a stage that meets the same fault twice says it once.
pub(crate) fn each_once(warnings: impl IntoIterator<Item = String>) -> Vec<String> {
    let mut unique: Vec<String> = Vec::new();
    for w in warnings {
        if !unique.contains(&w) {
            unique.push(w);
        }
    }
    unique
}
pub use handkin_io as io;
