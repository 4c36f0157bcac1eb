//! A serial line: a tty opened raw (8 data bits, no parity, no echo, no line discipline), read
//! a line at a time with a deadline, and the pseudo-terminal pair the firmware simulator and the
//! tests use in place of a USB serial adapter.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use arch3d_engine::{Error, Result};

use super::protocol::MAX_LINE;

/// One end of a serial line.
pub struct Port {
    file: File,
    name: String,
    pending: Vec<u8>,
}

/// Sets `fd` raw at 115 200 baud.
fn make_raw(fd: i32, name: &str) -> Result<()> {
    // SAFETY: termios is plain data; tcgetattr fills it for a valid fd and fails otherwise.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(Error::Device(format!(
                "{name}: not a serial line ({})",
                std::io::Error::last_os_error()
            )));
        }
        libc::cfmakeraw(&mut t);
        libc::cfsetispeed(&mut t, libc::B115200);
        libc::cfsetospeed(&mut t, libc::B115200);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(Error::Device(format!(
                "{name}: cannot set it raw ({})",
                std::io::Error::last_os_error()
            )));
        }
    }
    Ok(())
}

impl Port {
    /// Opens the serial line at `path` (a tty: `/dev/ttyUSB0`, `/dev/ttyACM0`, a pty's slave).
    pub fn open(path: &Path) -> Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| {
                Error::Device(format!(
                    "{}: cannot open the serial line ({e})",
                    path.display()
                ))
            })?;
        let name = path.display().to_string();
        make_raw(file.as_raw_fd(), &name)?;
        Ok(Self {
            file,
            name,
            pending: Vec::new(),
        })
    }

    /// The line's name (its path).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Writes `line` whole.
    pub fn write_line(&mut self, line: &str) -> Result<()> {
        let deadline = Instant::now() + Duration::from_millis(500);
        let mut rest = line.as_bytes();
        while !rest.is_empty() {
            match self.file.write(rest) {
                Ok(0) => return Err(Error::Device(format!("{}: the line is closed", self.name))),
                Ok(n) => rest = &rest[n..],
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock && Instant::now() < deadline =>
                {
                    self.wait(deadline, libc::POLLOUT)?;
                }
                Err(e) => return Err(Error::Device(format!("{}: write failed ({e})", self.name))),
            }
        }
        Ok(())
    }

    /// Waits until the line can be read (or written) or `deadline` passes; false on timeout.
    fn wait(&self, deadline: Instant, events: i16) -> Result<bool> {
        let left = deadline.saturating_duration_since(Instant::now());
        let mut fds = libc::pollfd {
            fd: self.file.as_raw_fd(),
            events,
            revents: 0,
        };
        let ms = left.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let n = unsafe { libc::poll(&mut fds, 1, ms) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(Error::Device(format!("{}: poll failed ({e})", self.name)));
        }
        if n > 0
            && fds.revents & (libc::POLLHUP | libc::POLLERR) != 0
            && fds.revents & libc::POLLIN == 0
        {
            return Err(Error::Device(format!(
                "{}: the other end hung up",
                self.name
            )));
        }
        Ok(n > 0)
    }

    /// The next line (newline stripped), or None when `timeout` passes first. A line longer
    /// than the protocol's longest is refused.
    pub fn read_line(&mut self, timeout: Duration) -> Result<Option<String>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(end) = self.pending.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.pending.drain(..=end).collect();
                let text = String::from_utf8_lossy(&line[..end]).into_owned();
                return Ok(Some(text));
            }
            if self.pending.len() > MAX_LINE {
                self.pending.clear();
                return Err(Error::Device(format!(
                    "{}: a line longer than {MAX_LINE} bytes",
                    self.name
                )));
            }
            let mut buf = [0u8; 256];
            match self.file.read(&mut buf) {
                Ok(0) => return Err(Error::Device(format!("{}: the line is closed", self.name))),
                Ok(n) => self.pending.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if !self.wait(deadline, libc::POLLIN)? && Instant::now() >= deadline {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::Device(format!("{}: read failed ({e})", self.name))),
            }
        }
    }

    /// Drops whatever has arrived and not been read (stale replies after a timeout).
    pub fn discard_input(&mut self) {
        self.pending.clear();
        let mut buf = [0u8; 256];
        while matches!(self.file.read(&mut buf), Ok(n) if n > 0) {}
    }
}

/// A pseudo-terminal pair: the master end as a [`Port`] (the firmware's side) and the path of
/// the slave (what a host opens as its serial line).
pub fn pty_pair() -> Result<(Port, PathBuf)> {
    // SAFETY: posix_openpt returns a new fd or -1; grantpt, unlockpt and ptsname_r act on it
    // and write at most `buf.len()` bytes into buf.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK);
        if fd < 0 {
            return Err(Error::Device(format!(
                "no pseudo-terminal ({})",
                std::io::Error::last_os_error()
            )));
        }
        let file = File::from_raw_fd(fd);
        let mut buf = [0 as libc::c_char; 128];
        if libc::grantpt(fd) != 0
            || libc::unlockpt(fd) != 0
            || libc::ptsname_r(fd, buf.as_mut_ptr(), buf.len()) != 0
        {
            return Err(Error::Device(format!(
                "the pseudo-terminal could not be set up ({})",
                std::io::Error::last_os_error()
            )));
        }
        let path = PathBuf::from(
            std::ffi::CStr::from_ptr(buf.as_ptr())
                .to_string_lossy()
                .into_owned(),
        );
        make_raw(fd, "pty master")?;
        Ok((
            Port {
                file,
                name: "pty master".into(),
                pending: Vec::new(),
            },
            path,
        ))
    }
}
