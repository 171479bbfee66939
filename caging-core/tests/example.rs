//! The library example (examples/closure_and_step.rs) computes what it claims: the example's
//! own `run` is compiled into this test.

#[allow(dead_code)]
#[path = "../examples/closure_and_step.rs"]
mod example;

use caging_core::{Command, Mode};

#[test]
fn the_example_closes_the_cage_and_its_first_step_moves_to_enclose() {
    let outcome = example::run().expect("the example's shapes are valid");
    let closure = outcome.closure;
    assert!(closure.closed, "{closure:?}");
    assert!(closure.margin_left > 0.04 && closure.margin_right > 0.04);
    assert!(closure.object_clearance >= 0.0);

    let step = outcome.step;
    assert_eq!(step.neighbours, Some((2, 1)));
    // From Approach, a nearly closed test hands over to Enclose (one transition per step).
    assert_eq!(step.mode, Mode::Enclose);
    let Command::Velocity(v) = step.command else {
        panic!("a holonomic robot gets a velocity, got {:?}", step.command);
    };
    assert!(v.is_finite() && v.length() <= 0.5 + 1e-12, "{v}");
}
