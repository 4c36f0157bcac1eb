//! The serial driver against the firmware simulator over a pseudo-terminal pair: the same
//! bytes a USB serial adapter would carry, through the kernel's tty layer.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use arch3d_engine::device::{ImplantRobot, RobotTarget};
use arch3d_engine::robot::{ControlOptions, Controller, Joints, Robot};
use arch3d_plugins::serial::protocol::{frame, unframe, Command, Reply};
use arch3d_plugins::serial::{pty_pair, Firmware, FirmwareConfig, Port, SerialRobot};
use arch3d_plugins::sim::robot::{nominal_robot_file, RobotErrors, SimRobot};

fn nominal() -> Robot {
    nominal_robot_file()
        .robot(std::path::Path::new("nominal"))
        .expect("valid")
}

fn config() -> FirmwareConfig {
    FirmwareConfig {
        rod_limit_steps: 60_000,
        stage_limit_steps: [16_000, 12_000],
        watchdog: Duration::from_millis(300),
        silent_after: None,
    }
}

/// The firmware serving a simulated robot on a fresh pty; the slave's path; its stop flag.
fn start(config: FirmwareConfig) -> (std::path::PathBuf, Arc<AtomicBool>, JoinHandle<SimRobot>) {
    let (master, slave) = pty_pair().expect("pty");
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let robot = SimRobot::new(&nominal(), RobotErrors::default(), 4);
    let handle = std::thread::spawn(move || {
        let mut firmware = Firmware::new(master, robot, config);
        firmware.serve(&flag).expect("served");
        firmware.into_robot()
    });
    (slave, stop, handle)
}

fn target() -> Joints {
    Joints {
        stage_mm: [6.0, -4.0],
        crank_rad: 1.9,
        roll_rad: 0.25,
    }
}

/// Over the pty the controller moves the robot onto the goal's counts and guides the slide,
/// exactly as on the simulator directly.
#[test]
fn the_controller_drives_the_robot_over_the_serial_line() {
    let (slave, stop, handle) = start(config());
    let model = nominal();
    let mut robot = SerialRobot::connect(&slave).expect("connected");
    let mut c = Controller::new(&mut robot, model, ControlOptions::default());
    let at = c.move_to(&target()).expect("moved");
    let hold = model.drive.encoder_counts(at.crank_rad, at.roll_rad);
    assert_eq!(
        hold,
        model
            .drive
            .encoder_counts(target().crank_rad, target().roll_rad)
    );
    let depth = c.guide_depth(65.0, hold, &mut |_| {}).expect("guided");
    assert!((0.0..=0.02 + 1e-9).contains(&(depth - 65.0)), "{depth}");
    drop(c);
    drop(robot);
    stop.store(true, Ordering::Relaxed);
    let sim = handle.join().expect("firmware thread");
    assert!((sim.slide_mm() - 65.0).abs() < 0.021);
}

/// A cable pulled mid-move: the driver's replies stop, the controller reports the lost
/// connection, and the firmware's watchdog stops the motors by itself.
#[test]
fn a_dropped_link_stops_the_robot() {
    let (slave, stop, handle) = start(FirmwareConfig {
        silent_after: Some(6),
        ..config()
    });
    let mut robot = SerialRobot::connect(&slave).expect("connected");
    let mut c = Controller::new(&mut robot, nominal(), ControlOptions::default());
    let e = c.move_to(&target()).expect_err("lost");
    let text = e.to_string();
    assert!(
        text.contains("connection to the robot lost") && text.contains("no reply"),
        "{text}"
    );
    assert!(text.contains("stop was not acknowledged"), "{text}");
    drop(c);
    drop(robot);
    // Past the watchdog, the firmware has stopped the motors on its own.
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let mut sim = handle.join().expect("firmware thread");
    let status = sim.status().expect("status");
    assert!(!status.moving);
    assert!(status.rod_steps[0].abs() < 60_000);
}

/// A garbled line is answered with ERR CHECKSUM, a move beyond the firmware's limits with ERR
/// RANGE, and the driver turns a refusal into an error naming it.
#[test]
fn bad_lines_and_out_of_range_moves_are_refused() {
    let (slave, stop, handle) = start(config());
    let mut host = Port::open(&slave).expect("open");
    let good = Command::Status.line(3);
    host.write_line(&good.replace("STATUS", "STATVS"))
        .expect("write");
    let reply = host
        .read_line(Duration::from_millis(500))
        .expect("read")
        .expect("a reply");
    let (_, reply) = unframe(&reply).and_then(Reply::parse).expect("framed");
    assert!(
        matches!(reply, Reply::Err(ref code, _) if code == "CHECKSUM"),
        "{reply:?}"
    );
    host.write_line(&frame("4 MOVE 1 2")).expect("write");
    let reply = host
        .read_line(Duration::from_millis(500))
        .expect("read")
        .expect("a reply");
    assert!(reply.contains("ERR"), "{reply}");
    drop(host);
    let mut robot = SerialRobot::connect(&slave).expect("connected");
    let e = robot
        .start_move(RobotTarget {
            rod_steps: [90_000, 0],
            stage_steps: [0, 0],
        })
        .expect_err("refused");
    assert!(e.to_string().contains("RANGE"), "{e}");
    drop(robot);
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("firmware thread");
}
