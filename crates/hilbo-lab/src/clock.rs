//! Session clocks for the runner.
//!
//! Session time is what the engine sees; the wall clock is what the operator
//! waits for. Two sources of session time:
//!
//! - [`SimClock`]: the simulated clock of the virtual subject. Session time
//!   advances only when the runner calls [`SimClock::advance_to`] (or waits
//!   for [`SimClock::deadline`] itself and calls [`SimClock::arrive`]), which waits
//!   on the wall clock for `Δt / speed` (`--speed 60`: one simulated minute
//!   per wall second; `--speed 1`: real time; `--speed max`: no waiting).
//!   Deadlines are computed from an anchor, `wall(t) = wall₀ + (t − t₀) /
//!   speed`, so per-step sleeping errors do not accumulate. If the runner
//!   falls behind by more than [`MAX_LAG`] (a long computation at a high
//!   speed), the anchor moves to the present: the simulated clock slips
//!   instead of racing through a burst of catch-up steps. Either way the
//!   sequence of session times, and so every decision, is the same: only
//!   the wall-clock pacing differs.
//! - [`CartClock`]: for an external source (TCP bridge, file replay) the
//!   session time is the cart's own clock, the breath timestamps. The clock
//!   holds the latest timestamp seen and never runs backwards (a timestamp
//!   going backwards is the breath filter's business; the clock simply does
//!   not follow it). It does not advance while the cart is silent; the wall
//!   clock is used only to measure silence, see
//!   [`crate::source::SourceActivity`].
//!
//! The wall clock is `tokio::time`, so tests run with a paused runtime clock
//! and no real waiting.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use tokio::time::Instant;

/// The largest speed factor accepted.
pub const MAX_SPEED_FACTOR: f64 = 1.0e6;

/// How late the simulated clock may fall behind its wall-clock schedule
/// before it slips (re-anchors) instead of catching up.
pub const MAX_LAG: Duration = Duration::from_millis(250);

/// Why a clock value is bad.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClockError {
    /// `--speed` text that is neither a number nor `max`.
    #[error("speed `{0}` must be a number in (0, 1000000] or `max`")]
    BadSpeed(String),
    /// A speed factor out of range.
    #[error("speed factor {0} must be a finite number in (0, 1000000]")]
    SpeedOutOfRange(f64),
    /// A session time that is NaN or infinite.
    #[error("session time {0} s is not a finite number")]
    NonFinite(f64),
    /// [`SimClock::advance_to`] asked to go back.
    #[error("the simulated clock cannot go back from {now_s} s to {target_s} s")]
    Backwards {
        /// The current session time.
        now_s: f64,
        /// The requested time.
        target_s: f64,
    },
}

/// How fast simulated time runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Simulated seconds per wall second (checked: finite, in (0, 1e6]).
    Factor(SpeedFactor),
    /// As fast as possible: no waiting.
    Max,
}

/// A checked speed factor.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct SpeedFactor(f64);

impl SpeedFactor {
    /// A factor in (0, [`MAX_SPEED_FACTOR`]].
    ///
    /// # Errors
    /// [`ClockError::SpeedOutOfRange`].
    pub fn new(factor: f64) -> Result<Self, ClockError> {
        if factor.is_finite() && factor > 0.0 && factor <= MAX_SPEED_FACTOR {
            Ok(Self(factor))
        } else {
            Err(ClockError::SpeedOutOfRange(factor))
        }
    }

    /// The factor.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl Speed {
    /// Real time (`--speed 1`).
    pub const REAL_TIME: Speed = Speed::Factor(SpeedFactor(1.0));

    /// The default of `hilbo run` (`--speed 60`).
    pub const DEFAULT: Speed = Speed::Factor(SpeedFactor(60.0));

    /// A speed factor.
    ///
    /// # Errors
    /// [`ClockError::SpeedOutOfRange`].
    pub fn factor(factor: f64) -> Result<Self, ClockError> {
        SpeedFactor::new(factor).map(Speed::Factor)
    }

    /// Parse `--speed`: a number (`60`, `1`, `0.5`, `60x`) or `max`.
    ///
    /// # Errors
    /// [`ClockError::BadSpeed`], [`ClockError::SpeedOutOfRange`].
    ///
    /// ```
    /// use hilbo_lab::clock::Speed;
    /// assert_eq!(Speed::parse("max")?, Speed::Max);
    /// assert_eq!(Speed::parse("60")?, Speed::factor(60.0)?);
    /// assert!(Speed::parse("0").is_err());
    /// # Ok::<(), hilbo_lab::clock::ClockError>(())
    /// ```
    pub fn parse(text: &str) -> Result<Self, ClockError> {
        let t = text.trim();
        if t.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        let number = t.strip_suffix(['x', 'X']).unwrap_or(t);
        let factor: f64 = number
            .parse()
            .map_err(|_| ClockError::BadSpeed(text.to_string()))?;
        Speed::factor(factor)
    }

    /// Wall time that `session_s` simulated seconds take (`None` for
    /// [`Speed::Max`]; zero for a non-positive or NaN span).
    pub fn wall_for(self, session_s: f64) -> Option<Duration> {
        match self {
            Speed::Max => None,
            Speed::Factor(f) => Some(duration_from_secs(session_s / f.0)),
        }
    }

    /// Simulated seconds that pass in `wall` (`None` for [`Speed::Max`]).
    pub fn session_for(self, wall: Duration) -> Option<f64> {
        match self {
            Speed::Max => None,
            Speed::Factor(f) => Some(wall.as_secs_f64() * f.0),
        }
    }
}

impl Default for Speed {
    fn default() -> Self {
        Speed::DEFAULT
    }
}

impl FromStr for Speed {
    type Err = ClockError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Speed::parse(s)
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Speed::Max => f.write_str("max"),
            Speed::Factor(x) => write!(f, "{}", x.0),
        }
    }
}

fn duration_from_secs(secs: f64) -> Duration {
    if secs.is_nan() || secs <= 0.0 {
        Duration::ZERO
    } else {
        Duration::try_from_secs_f64(secs).unwrap_or(Duration::MAX)
    }
}

/// The simulated session clock (see the module documentation).
#[derive(Debug, Clone)]
pub struct SimClock {
    speed: Speed,
    now_s: f64,
    anchor_s: f64,
    anchor_wall: Instant,
    slipped: Duration,
}

impl SimClock {
    /// A clock at session time `start_s`, anchored to the wall clock now.
    ///
    /// # Errors
    /// [`ClockError::NonFinite`].
    pub fn new(start_s: f64, speed: Speed) -> Result<Self, ClockError> {
        if !start_s.is_finite() {
            return Err(ClockError::NonFinite(start_s));
        }
        Ok(Self {
            speed,
            now_s: start_s,
            anchor_s: start_s,
            anchor_wall: Instant::now(),
            slipped: Duration::ZERO,
        })
    }

    /// The current session time (s).
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// The speed.
    pub fn speed(&self) -> Speed {
        self.speed
    }

    /// Change the speed from now on (re-anchors at the present).
    pub fn set_speed(&mut self, speed: Speed) {
        self.speed = speed;
        self.reanchor();
    }

    /// Total wall time by which the clock slipped behind its schedule.
    pub fn slipped(&self) -> Duration {
        self.slipped
    }

    fn reanchor(&mut self) {
        self.anchor_s = self.now_s;
        self.anchor_wall = Instant::now();
    }

    /// The wall-clock instant at which session time `session_s` is due
    /// (`None` for [`Speed::Max`]).
    pub fn deadline(&self, session_s: f64) -> Option<Instant> {
        self.speed
            .wall_for(session_s - self.anchor_s)
            .map(|d| self.anchor_wall.checked_add(d).unwrap_or(self.anchor_wall))
    }

    /// Wait until session time `session_s` is due, then set the clock to it.
    /// Advancing to the current time returns at once.
    ///
    /// # Errors
    /// [`ClockError::NonFinite`], [`ClockError::Backwards`].
    pub async fn advance_to(&mut self, session_s: f64) -> Result<(), ClockError> {
        if !session_s.is_finite() {
            return Err(ClockError::NonFinite(session_s));
        }
        if session_s < self.now_s {
            return Err(ClockError::Backwards {
                now_s: self.now_s,
                target_s: session_s,
            });
        }
        if let Some(deadline) = self.deadline(session_s) {
            tokio::time::sleep_until(deadline).await;
        }
        self.arrive(session_s);
        Ok(())
    }

    /// Set the clock to `session_s` without waiting (the caller waited for
    /// [`SimClock::deadline`] itself, in slices). A time before the present
    /// or not finite leaves the clock where it is. If the wall clock is more
    /// than [`MAX_LAG`] past the deadline, the clock slips (re-anchors).
    pub fn arrive(&mut self, session_s: f64) {
        if !session_s.is_finite() || session_s < self.now_s {
            return;
        }
        let late = self
            .deadline(session_s)
            .map(|deadline| Instant::now().saturating_duration_since(deadline));
        self.now_s = session_s;
        if let Some(late) = late.filter(|late| *late > MAX_LAG) {
            self.slipped += late;
            self.reanchor();
        }
    }

    /// The session time the wall clock has reached on the schedule, never
    /// before the present session time (`None` for [`Speed::Max`]).
    pub fn reached_s(&self) -> Option<f64> {
        self.speed
            .session_for(Instant::now().saturating_duration_since(self.anchor_wall))
            .map(|s| (self.anchor_s + s).max(self.now_s))
    }

    /// [`SimClock::advance_to`] by `dt_s` seconds from now.
    ///
    /// # Errors
    /// As [`SimClock::advance_to`] (a negative `dt_s` goes back).
    pub async fn advance_by(&mut self, dt_s: f64) -> Result<(), ClockError> {
        self.advance_to(self.now_s + dt_s).await
    }
}

/// How a cart timestamp relates to the clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CartStep {
    /// The first timestamp.
    First,
    /// Later than every earlier timestamp, by this many seconds.
    Forward(f64),
    /// Equal to the latest timestamp.
    Repeated,
    /// Earlier than the latest timestamp, by this many seconds (the clock
    /// stays where it was).
    Backwards(f64),
    /// NaN or infinite (ignored).
    NonFinite,
}

/// Session time from the cart's breath timestamps (see the module
/// documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CartClock {
    latest_s: Option<f64>,
}

impl CartClock {
    /// A clock that has seen no breath.
    pub fn new() -> Self {
        Self::default()
    }

    /// Take a breath timestamp into account.
    pub fn observe(&mut self, time_s: f64) -> CartStep {
        if !time_s.is_finite() {
            return CartStep::NonFinite;
        }
        match self.latest_s {
            None => {
                self.latest_s = Some(time_s);
                CartStep::First
            }
            Some(latest) if time_s > latest => {
                self.latest_s = Some(time_s);
                CartStep::Forward(time_s - latest)
            }
            Some(latest) if time_s < latest => CartStep::Backwards(latest - time_s),
            Some(_) => CartStep::Repeated,
        }
    }

    /// The session time: the latest cart timestamp, `None` before the first.
    pub fn now_s(&self) -> Option<f64> {
        self.latest_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn parse_speed() {
        assert_eq!(Speed::parse("max"), Ok(Speed::Max));
        assert_eq!(Speed::parse(" MAX "), Ok(Speed::Max));
        assert_eq!(Speed::parse("60"), Speed::factor(60.0));
        assert_eq!(Speed::parse("60x"), Speed::factor(60.0));
        assert_eq!(Speed::parse("0.5"), Speed::factor(0.5));
        assert_eq!(
            Speed::parse("fast"),
            Err(ClockError::BadSpeed("fast".into()))
        );
        assert_eq!(Speed::parse("0"), Err(ClockError::SpeedOutOfRange(0.0)));
        assert_eq!(Speed::parse("-2"), Err(ClockError::SpeedOutOfRange(-2.0)));
        assert!(matches!(Speed::parse("NaN"), Err(ClockError::SpeedOutOfRange(x)) if x.is_nan()));
        assert!(Speed::parse("inf").is_err());
        assert!(Speed::parse("1e7").is_err());
        assert_eq!(Speed::DEFAULT.to_string(), "60");
        assert_eq!(Speed::Max.to_string().parse::<Speed>(), Ok(Speed::Max));
    }

    #[test]
    fn speed_arithmetic_is_inverse() {
        for factor in [0.5, 1.0, 60.0, 1000.0] {
            let speed = Speed::factor(factor).unwrap();
            let wall = speed.wall_for(120.0).unwrap();
            assert!(close(wall.as_secs_f64(), 120.0 / factor));
            assert!(close(speed.session_for(wall).unwrap(), 120.0));
        }
        assert_eq!(Speed::DEFAULT.wall_for(60.0), Some(Duration::from_secs(1)));
        assert_eq!(Speed::Max.wall_for(60.0), None);
        assert_eq!(Speed::Max.session_for(Duration::from_secs(1)), None);
        assert_eq!(Speed::REAL_TIME.wall_for(-3.0), Some(Duration::ZERO));
        assert_eq!(Speed::REAL_TIME.wall_for(f64::NAN), Some(Duration::ZERO));
    }

    #[tokio::test(start_paused = true)]
    async fn sim_clock_sleeps_dt_over_speed() {
        let start = Instant::now();
        let mut clock = SimClock::new(100.0, Speed::factor(60.0).unwrap()).unwrap();
        clock.advance_to(160.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_secs(1));
        assert!(close(clock.now_s(), 160.0));
        clock.advance_by(30.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_millis(1500));
        // Advancing to the present does not wait.
        clock.advance_to(190.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_millis(1500));
        assert_eq!(clock.slipped(), Duration::ZERO);
    }

    #[tokio::test(start_paused = true)]
    async fn sim_clock_deadlines_do_not_accumulate_error() {
        // 1000 steps of 1/3 s at real time: the end is due at exactly 1000/3 s
        // after the start, not at the sum of 1000 rounded sleeps.
        let start = Instant::now();
        let mut clock = SimClock::new(0.0, Speed::REAL_TIME).unwrap();
        for i in 1..=1000 {
            clock.advance_to(f64::from(i) / 3.0).await.unwrap();
        }
        let elapsed = (Instant::now() - start).as_secs_f64();
        assert!((elapsed - 1000.0 / 3.0).abs() < 2e-3, "{elapsed}");
    }

    #[tokio::test(start_paused = true)]
    async fn max_speed_never_sleeps() {
        let start = Instant::now();
        let mut clock = SimClock::new(0.0, Speed::Max).unwrap();
        clock.advance_to(3600.0).await.unwrap();
        assert_eq!(Instant::now(), start);
        assert!(close(clock.now_s(), 3600.0));
        assert_eq!(clock.deadline(7200.0), None);
    }

    #[tokio::test(start_paused = true)]
    async fn late_clock_slips_instead_of_bursting() {
        let start = Instant::now();
        let mut clock = SimClock::new(0.0, Speed::REAL_TIME).unwrap();
        // The runner is busy for 10 s of wall time while 1 s of session time is due.
        tokio::time::advance(Duration::from_secs(10)).await;
        clock.advance_to(1.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_secs(10));
        assert_eq!(clock.slipped(), Duration::from_secs(9));
        // The next second is due one wall second from now, not at once.
        clock.advance_to(2.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_secs(11));
    }

    #[tokio::test(start_paused = true)]
    async fn set_speed_reanchors() {
        let start = Instant::now();
        let mut clock = SimClock::new(0.0, Speed::REAL_TIME).unwrap();
        clock.advance_to(2.0).await.unwrap();
        clock.set_speed(Speed::factor(10.0).unwrap());
        clock.advance_to(12.0).await.unwrap();
        assert_eq!(Instant::now() - start, Duration::from_secs(3));
    }

    #[tokio::test(start_paused = true)]
    async fn sim_clock_rejects_bad_targets() {
        let mut clock = SimClock::new(5.0, Speed::Max).unwrap();
        assert_eq!(
            clock.advance_to(4.0).await,
            Err(ClockError::Backwards {
                now_s: 5.0,
                target_s: 4.0
            })
        );
        assert!(matches!(
            clock.advance_to(f64::NAN).await,
            Err(ClockError::NonFinite(_))
        ));
        assert!(SimClock::new(f64::INFINITY, Speed::Max).is_err());
        assert!(close(clock.now_s(), 5.0));
    }

    #[tokio::test(start_paused = true)]
    async fn arrive_and_reached_follow_the_schedule() {
        let mut clock = SimClock::new(10.0, Speed::factor(10.0).unwrap()).unwrap();
        tokio::time::advance(Duration::from_secs(2)).await;
        assert!(close(clock.reached_s().unwrap(), 30.0));
        clock.arrive(30.0);
        assert!(close(clock.now_s(), 30.0));
        assert_eq!(clock.slipped(), Duration::ZERO, "on time");
        clock.arrive(20.0);
        assert!(close(clock.now_s(), 30.0), "never backwards");
        // 10 wall seconds late for 40 s: the clock slips and re-anchors.
        tokio::time::advance(Duration::from_secs(9)).await;
        clock.arrive(40.0);
        assert_eq!(clock.slipped(), Duration::from_secs(8));
        assert!(close(clock.reached_s().unwrap(), 40.0));
        let max = SimClock::new(0.0, Speed::Max).unwrap();
        assert_eq!(max.reached_s(), None);
    }

    #[test]
    fn cart_clock_follows_the_latest_timestamp() {
        let mut clock = CartClock::new();
        assert_eq!(clock.now_s(), None);
        assert_eq!(clock.observe(10.0), CartStep::First);
        assert_eq!(clock.observe(12.5), CartStep::Forward(2.5));
        assert_eq!(clock.observe(12.5), CartStep::Repeated);
        assert_eq!(clock.observe(11.0), CartStep::Backwards(1.5));
        assert_eq!(clock.now_s(), Some(12.5));
        assert_eq!(clock.observe(f64::NAN), CartStep::NonFinite);
        assert_eq!(clock.observe(15.0), CartStep::Forward(2.5));
        assert_eq!(clock.now_s(), Some(15.0));
    }
}
