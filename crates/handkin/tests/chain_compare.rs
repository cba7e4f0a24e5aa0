//! The whole-chain fit against the hierarchical calibration
//! (`handkin::experiments::chain_compare`, `handkin reproduce chain`), on two
//! shortened trials of the coupled motion: the structure of its result and
//! files, and the chain's errors within the per-class limits of
//! `tests/coupled.rs`, which are what a plain least-squares calibration
//! reaches on an independent virtual hand (issue 12), not what the chain
//! happens to give.

mod common;

use handkin::calibrate::CalMethod;
use handkin::experiments::chain_compare::{
    CSV_HEADER, ChainCompareSettings, Class, Hand, METHODS, run, worst_axis_deg,
};
use handkin::model::JointId;
use handkin::virtual_hand::Dof;

/// The wrist's centre limit in `tests/coupled.rs` is the larger of 1.0 mm
/// and 1.1 times a plain least-squares centre's error on the same trial;
/// here it is the fixed 1.0 mm of `common::plain_fit_limits`, the stricter.
use common::plain_fit_limits as limits;

#[test]
fn the_chain_stays_within_a_plain_fits_limits_on_two_coupled_trials() {
    // Two seeds, both conventions, the paper's noise and artefact, a
    // shortened trial (the whole coupled motion in fewer frames) so that the
    // test runs at the test profile's optimisation.
    let settings = ChainCompareSettings {
        trials: 2,
        subjects: 0,
        duration_s: 7.5,
        ..ChainCompareSettings::default()
    };
    let r = run(&settings, &|| {});

    // Structure: one entry per trial, both calibrations, 16 joints each.
    assert_eq!(r.trials.len(), 2);
    assert_eq!(r.failures(), 0, "{:#?}", r.trials);
    assert_eq!(r.trials[0].hand, Hand::AdultMale(Dof::Abduction));
    assert_eq!(r.trials[1].hand, Hand::AdultMale(Dof::Flexion));
    for t in &r.trials {
        assert_eq!(t.hierarchical.errors.len(), 16);
        assert_eq!(t.chain.errors.len(), 16);
        assert!(t.hierarchical.seconds > 0.0 && t.chain.seconds > 0.0);
    }
    let rows = r.rows();
    assert_eq!(rows.len(), Class::ALL.len());
    for row in &rows {
        let n = JointId::all()
            .into_iter()
            .filter(|j| Class::of(*j) == row.class)
            .count()
            * 2;
        for s in [
            row.hierarchical.center_mm,
            row.hierarchical.axis_deg,
            row.chain.center_mm,
            row.chain.axis_deg,
        ] {
            assert_eq!(s.n, n, "{}", row.class);
            assert!(s.median.is_finite() && s.median <= s.max, "{}", row.class);
        }
    }
    assert_eq!(r.seconds(CalMethod::Chain).n, 2);

    // The files: the CSV has every joint of every trial and method.
    let csv = r.csv();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER));
    assert_eq!(lines.count(), 2 * METHODS.len() * 16, "{csv}");
    let md = r.markdown();
    for class in Class::ALL {
        assert!(md.contains(&format!("| {} |", class.name())), "{md}");
    }
    assert!(md.contains("The issue's bar"), "{md}");

    // The chain within the issue-12 limits, joint by joint.
    let mut report = String::new();
    for t in &r.trials {
        for (j, e) in &t.chain.errors {
            report.push_str(&format!(
                "seed {} {j}: {:.2} mm, worst axis {:.2} deg\n",
                t.seed,
                e.center_mm,
                worst_axis_deg(e)
            ));
        }
    }
    for t in &r.trials {
        for (j, e) in &t.chain.errors {
            let (c_max, a_max) = limits(Class::of(*j));
            assert!(
                e.center_mm <= c_max && worst_axis_deg(e) <= a_max,
                "seed {} {j}: {e:?} (limits {c_max} mm, {a_max} deg)\n{report}",
                t.seed
            );
        }
    }
}
