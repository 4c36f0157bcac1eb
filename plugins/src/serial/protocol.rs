//! The robot controller's line protocol (documented in `docs/robot.md`): ASCII lines
//! `$<seq> <WORD> <args…>*<XX>\n`, where `seq` is the host's sequence number (0–999, echoed by
//! the reply), `XX` the XOR of every byte between `$` and `*` in two upper-case hex digits (as
//! NMEA 0183). Each command is answered by one reply with its sequence number.

use arch3d_engine::device::{DepthCue, RobotStatus, RobotTarget};

/// The protocol version `HELLO` answers.
pub const VERSION: &str = "ARCH3D-ROBOT 1";

/// Longest line either side sends (bytes, newline included): a status reply is under 120.
pub const MAX_LINE: usize = 256;

/// What the host sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Asks for the protocol version.
    Hello,
    /// Starts a move to absolute step counters.
    Move(RobotTarget),
    /// Asks for the status.
    Status,
    /// Stops every motor.
    Stop,
    /// Shows a depth cue.
    Cue(DepthCue),
}

/// What the controller answers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// Done; for HELLO, the version.
    Ok(Option<String>),
    /// The status.
    Status(RobotStatus),
    /// Refused: a code and a message (`CHECKSUM`, `SYNTAX`, `RANGE`, `FAULT`).
    Err(String, String),
}

/// The XOR checksum of `body`.
pub fn checksum(body: &str) -> u8 {
    body.bytes().fold(0, |a, b| a ^ b)
}

/// `body` framed as a line: `$body*XX\n`.
pub fn frame(body: &str) -> String {
    format!("${body}*{:02X}\n", checksum(body))
}

/// The body of a framed line, or why it is not one.
pub fn unframe(line: &str) -> Result<&str, String> {
    let line = line.trim_end_matches(['\r', '\n']);
    let inner = line
        .strip_prefix('$')
        .ok_or_else(|| format!("line '{line}' does not start with '$'"))?;
    let (body, sum) = inner
        .rsplit_once('*')
        .ok_or_else(|| format!("line '{line}' has no '*' checksum"))?;
    let sum = u8::from_str_radix(sum, 16)
        .ok()
        .filter(|_| sum.len() == 2)
        .ok_or_else(|| format!("line '{line}': checksum '{sum}' is not two hex digits"))?;
    if checksum(body) != sum {
        return Err(format!(
            "line '{line}': checksum {sum:02X}, the body's is {:02X}",
            checksum(body)
        ));
    }
    Ok(body)
}

fn cue_word(cue: DepthCue) -> &'static str {
    match cue {
        DepthCue::Off => "OFF",
        DepthCue::Advance => "ADVANCE",
        DepthCue::Near => "NEAR",
        DepthCue::Stop => "STOP",
    }
}

fn numbers<const N: usize>(words: &[&str], what: &str) -> Result<[i64; N], String> {
    if words.len() != N {
        return Err(format!("{what} takes {N} numbers, got {}", words.len()));
    }
    let mut out = [0i64; N];
    for (o, w) in out.iter_mut().zip(words) {
        *o = w
            .parse()
            .map_err(|_| format!("{what}: '{w}' is not an integer"))?;
    }
    Ok(out)
}

fn split_seq(body: &str) -> Result<(u16, Vec<&str>), String> {
    let mut words = body.split(' ');
    let seq = words
        .next()
        .and_then(|w| w.parse::<u16>().ok())
        .filter(|s| *s < 1000)
        .ok_or_else(|| format!("'{body}' does not start with a sequence number 0–999"))?;
    Ok((seq, words.collect()))
}

impl Command {
    /// The command's line with sequence number `seq`.
    pub fn line(&self, seq: u16) -> String {
        let body = match self {
            Self::Hello => format!("{seq} HELLO"),
            Self::Move(t) => format!(
                "{seq} MOVE {} {} {} {}",
                t.rod_steps[0], t.rod_steps[1], t.stage_steps[0], t.stage_steps[1]
            ),
            Self::Status => format!("{seq} STATUS"),
            Self::Stop => format!("{seq} STOP"),
            Self::Cue(c) => format!("{seq} CUE {}", cue_word(*c)),
        };
        frame(&body)
    }

    /// Parses a command's body (after [`unframe`]).
    pub fn parse(body: &str) -> Result<(u16, Self), String> {
        let (seq, words) = split_seq(body)?;
        let (word, args) = words
            .split_first()
            .ok_or_else(|| format!("'{body}' has no command"))?;
        let command = match *word {
            "HELLO" if args.is_empty() => Self::Hello,
            "STATUS" if args.is_empty() => Self::Status,
            "STOP" if args.is_empty() => Self::Stop,
            "MOVE" => {
                let [r1, r2, x, y] = numbers::<4>(args, "MOVE")?;
                Self::Move(RobotTarget {
                    rod_steps: [r1, r2],
                    stage_steps: [x, y],
                })
            }
            "CUE" => Self::Cue(match args {
                ["OFF"] => DepthCue::Off,
                ["ADVANCE"] => DepthCue::Advance,
                ["NEAR"] => DepthCue::Near,
                ["STOP"] => DepthCue::Stop,
                _ => return Err(format!("CUE takes OFF, ADVANCE, NEAR or STOP: '{body}'")),
            }),
            _ => return Err(format!("unknown command '{body}'")),
        };
        Ok((seq, command))
    }
}

impl Reply {
    /// The reply's line to the command numbered `seq`.
    pub fn line(&self, seq: u16) -> String {
        let body = match self {
            Self::Ok(None) => format!("{seq} OK"),
            Self::Ok(Some(text)) => format!("{seq} OK {text}"),
            Self::Status(s) => format!(
                "{seq} ST {} {} {} {} {} {} {} {}",
                s.rod_steps[0],
                s.rod_steps[1],
                s.stage_steps[0],
                s.stage_steps[1],
                s.encoder_counts[0],
                s.encoder_counts[1],
                s.slide_um,
                u8::from(s.moving)
            ),
            Self::Err(code, text) => format!("{seq} ERR {code} {text}"),
        };
        frame(&body)
    }

    /// Parses a reply's body (after [`unframe`]).
    pub fn parse(body: &str) -> Result<(u16, Self), String> {
        let (seq, words) = split_seq(body)?;
        let reply = match words.as_slice() {
            ["OK"] => Self::Ok(None),
            ["OK", rest @ ..] => Self::Ok(Some(rest.join(" "))),
            ["ST", rest @ ..] => {
                let [r1, r2, x, y, e1, e2, slide, moving] = numbers::<8>(rest, "ST")?;
                if !(moving == 0 || moving == 1) {
                    return Err(format!("ST: moving is {moving}, not 0 or 1"));
                }
                Self::Status(RobotStatus {
                    rod_steps: [r1, r2],
                    stage_steps: [x, y],
                    encoder_counts: [e1, e2],
                    slide_um: slide,
                    moving: moving == 1,
                })
            }
            ["ERR", code, rest @ ..] => Self::Err((*code).into(), rest.join(" ")),
            _ => return Err(format!("unknown reply '{body}'")),
        };
        Ok((seq, reply))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every command and reply survives a round trip through its line; a flipped bit, a
    /// missing checksum and a bad number are refused with the reason.
    #[test]
    fn lines_round_trip_and_bad_lines_are_named() {
        let commands = [
            Command::Hello,
            Command::Move(RobotTarget {
                rod_steps: [-31288, 7534],
                stage_steps: [2400, -2000],
            }),
            Command::Status,
            Command::Stop,
            Command::Cue(DepthCue::Near),
        ];
        for (i, c) in commands.iter().enumerate() {
            let seq = (i as u16 + 997) % 1000;
            let line = c.line(seq);
            let (back_seq, back) = Command::parse(unframe(&line).unwrap_or("")).expect("parses");
            assert_eq!((back_seq, back), (seq, *c));
        }
        let status = Reply::Status(RobotStatus {
            rod_steps: [1, -2],
            stage_steps: [3, -4],
            encoder_counts: [4954, -652],
            slide_um: 71300,
            moving: true,
        });
        for r in [
            status,
            Reply::Ok(Some(VERSION.into())),
            Reply::Err("RANGE".into(), "rod 1".into()),
        ] {
            let line = r.line(7);
            assert_eq!(Reply::parse(unframe(&line).unwrap_or("")), Ok((7, r)));
        }
        // NMEA's own example sentence checks.
        assert_eq!(checksum("GPGLL,5300.97914,N,00259.98174,E,125926,A"), 0x28);
        let good = Command::Status.line(5);
        let flipped = good.replace("STATUS", "STATVS");
        assert!(unframe(&flipped).expect_err("bad").contains("checksum"));
        assert!(unframe("$5 STATUS\n").expect_err("bad").contains("no '*'"));
        let bad_number = frame("5 MOVE 1 2 x 4");
        let e = Command::parse(unframe(&bad_number).unwrap_or("")).expect_err("bad");
        assert!(e.contains("'x' is not an integer"), "{e}");
    }
}
