//! The operator line protocol and the clamp to the trained ranges.

use deploy::command::{parse_line, Command, CommandLimits};

#[test]
fn parses_and_clamps() {
    assert_eq!(
        parse_line("v 0.5 0 -0.2"),
        Ok(Command::Velocity([0.5, 0.0, -0.2]))
    );
    assert_eq!(parse_line("h 0.2"), Ok(Command::Height(0.2)));
    assert_eq!(parse_line(" gc 0.1 "), Ok(Command::Clearance(0.1)));
    for stop in ["stop", "q", "", "   "] {
        assert_eq!(parse_line(stop), Ok(Command::Stop), "{stop:?}");
    }
    assert_eq!(parse_line("stand"), Ok(Command::Stand));
    assert_eq!(parse_line("walk"), Ok(Command::Walk));
    assert_eq!(parse_line("passive"), Ok(Command::Passive));
    assert_eq!(parse_line("quit"), Ok(Command::Quit));
    for bad in [
        "h",
        "h 0.2 0.3",
        "v 1 2",
        "h nan",
        "h inf",
        "fly",
        "v 1 2 3 4",
        "h x",
    ] {
        assert!(parse_line(bad).is_err(), "{bad:?}");
    }
    let l = CommandLimits::default();
    assert_eq!(l.clamp(Command::Height(0.5)), Command::Height(0.32));
    assert_eq!(l.clamp(Command::Height(0.1)), Command::Height(0.17));
    assert_eq!(l.clamp(Command::Clearance(-1.0)), Command::Clearance(0.0));
    assert_eq!(l.clamp(Command::Clearance(0.2)), Command::Clearance(0.12));
    assert_eq!(
        l.clamp(Command::Velocity([3.0, -3.0, 0.5])),
        Command::Velocity([1.0, -1.0, 0.5])
    );
    assert_eq!(l.clamp(Command::Stop), Command::Stop);
}

/// The zenoh command key's `RobotCommand`: stop → only Stop; otherwise velocity, h and g_c,
/// which the runtime clamps to the trained ranges; a full queue drops and counts.
#[test]
fn robot_commands_expand_clamp_and_drop() {
    use deploy::command::{expand_robot_command, robot_commands, CommandSource};
    let rc = broker::RobotCommand {
        vx: 3.0,
        vy: -0.5,
        yaw_rate: 0.25,
        h: 0.5,
        g_c: -0.1,
        stop: false,
    };
    let mut out = [Command::Stop; 3];
    assert_eq!(expand_robot_command(&rc, &mut out), 3);
    let l = CommandLimits::default();
    let clamped: Vec<Command> = out.iter().map(|c| l.clamp(*c)).collect();
    assert_eq!(
        clamped,
        vec![
            Command::Velocity([1.0, -0.5, 0.25]),
            Command::Height(0.32),
            Command::Clearance(0.0)
        ]
    );
    let stop = broker::RobotCommand { stop: true, ..rc };
    assert_eq!(expand_robot_command(&stop, &mut out), 1);
    assert_eq!(out[0], Command::Stop);

    let (tx, mut src) = robot_commands(2);
    assert!(tx.offer(rc));
    assert!(tx.offer(stop));
    assert!(!tx.offer(rc), "third does not fit");
    let got: Vec<Command> = std::iter::from_fn(|| src.poll()).collect();
    assert_eq!(got.len(), 4);
    assert_eq!(got[3], Command::Stop);
    use std::sync::atomic::Ordering;
    assert_eq!(tx.counters.queued.load(Ordering::SeqCst), 2);
    assert_eq!(tx.counters.dropped_full.load(Ordering::SeqCst), 1);
}
