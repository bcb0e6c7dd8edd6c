//! The DJI app link's ports, caps and timings: the `[dji_link]` table of the settings file.

use serde::{Deserialize, Serialize};

/// Settings of the DJI app link (dji-app-link.md §1, §2, §3, §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DjiLinkConfig {
    /// The app's image and event port (app to board).
    pub image_port: u16,
    /// The command port (board to app).
    pub command_port: u16,
    /// A frame whose length prefix is larger is refused and the connection reset, bytes.
    pub max_frame_bytes: usize,
    /// No image for this long: motion commands are replaced by the neutral line, seconds.
    pub frame_stale_s: f64,
    /// The runner's newest command older than this is replaced by the neutral line, seconds.
    pub command_stale_s: f64,
    /// Command lines per second (the app reads at most about 20 and actuates at 10).
    pub line_rate_hz: f64,
    /// How old an image is when it arrives (the wire carries no timestamp), seconds.
    pub image_latency_s: f64,
    /// After the operator's takeoff, `precision_hover` must come within this, seconds.
    pub takeoff_timeout_s: f64,
    /// DJI's automatic takeoff height (1.2 m on the Spark), metres.
    pub takeoff_height_m: f64,
    /// A line that cannot be written within this closes the session, seconds.
    pub write_timeout_s: f64,
    /// The phone must connect within this after the start, seconds.
    pub connect_timeout_s: f64,
    /// Once airborne, no session for this long ends the run as a lost link, seconds.
    pub link_lost_s: f64,
}

impl Default for DjiLinkConfig {
    fn default() -> Self {
        DjiLinkConfig {
            image_port: 14555,
            command_port: 14556,
            max_frame_bytes: 8 << 20,
            frame_stale_s: 0.5,
            command_stale_s: 0.3,
            line_rate_hz: 10.0,
            image_latency_s: 1.0,
            // 30 s of DJI's takeoff plus the app's 1 s flight-state polling (§5 G9).
            takeoff_timeout_s: 33.0,
            takeoff_height_m: 1.2,
            write_timeout_s: 1.0,
            connect_timeout_s: 300.0,
            link_lost_s: 3.0,
        }
    }
}

impl DjiLinkConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// The first field out of range, named, with its range.
    pub fn validate(&self) -> Result<(), String> {
        let within =
            |name, v, min, max| crate::vehicle::check_setting("dji_link", name, v, min, max);
        within(
            "max_frame_bytes",
            self.max_frame_bytes as f64,
            1024.0,
            256.0 * 1048576.0,
        )?;
        within("frame_stale_s", self.frame_stale_s, 0.1, 5.0)?;
        // Two line periods at the slowest rate: a fresh command is never zeroed between lines.
        within("command_stale_s", self.command_stale_s, 0.1, 2.0)?;
        // Above 20 Hz the app's one-line-per-tick reader falls behind without bound (§3.1).
        within("line_rate_hz", self.line_rate_hz, 5.0, 20.0)?;
        within("image_latency_s", self.image_latency_s, 0.0, 5.0)?;
        within("takeoff_timeout_s", self.takeoff_timeout_s, 3.0, 120.0)?;
        within("takeoff_height_m", self.takeoff_height_m, 0.3, 10.0)?;
        // The app drops the session after 1.5 s without a byte.
        within("write_timeout_s", self.write_timeout_s, 0.1, 1.4)?;
        within("connect_timeout_s", self.connect_timeout_s, 1.0, 3600.0)?;
        within("link_lost_s", self.link_lost_s, 0.5, 30.0)?;
        // Port 0 (both) asks the system for free ports: tests and the phone double.
        if self.image_port == self.command_port && self.image_port != 0 {
            return Err(format!(
                "dji_link.image_port and command_port are both {}",
                self.image_port
            ));
        }
        Ok(())
    }
}
