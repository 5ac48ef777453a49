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
