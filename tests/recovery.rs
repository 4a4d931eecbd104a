//! The recovery policy after a gap (`[recovery]`) decides from the blocks' times only: at
//! logical time every interval is one step, so enabling it changes nothing there (the
//! in-process and lockstep executors stay bit-equal with it on).

use flotilla::config::Config;
use flotilla::exec::inprocess;

#[test]
fn at_logical_time_the_recovery_policy_finds_no_gap_and_changes_nothing() {
    let mut c = Config::paper();
    c.duration = 3.0;
    let off = inprocess::run(&c, None).unwrap();
    c.recovery.enabled = true;
    c.recovery.gap_steps = 1;
    c.recovery.ramp_cycles = 100;
    let on = inprocess::run(&c, None).unwrap();
    assert_eq!(on.output_digest, off.output_digest);
    assert_eq!(on.fleet, off.fleet);
}
