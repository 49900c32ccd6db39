//! The one retry loop of every request the supervisor makes of the autopilot: commands
//! ([`Supervisor::command_until`]) and parameter reads and writes ([`super::params`]).
//!
//! [`Patience`] says how often a request is made and how long each attempt waits; a
//! [`Request`] says what an attempt sends and how its answer is recognised. An attempt that
//! times out is logged and made again (after the back-off, if any); an [`Interrupt`] (safety
//! trip, lost heartbeat, failed link) ends the loop at once as an error; running out of
//! attempts is not an error here ([`Retried::Exhausted`]): each caller says what it means
//! (a [`CommandFailed`], an unreadable parameter, an unconfirmed write).
//!
//! [`Interrupt`]: super::Interrupt

use std::time::Duration;

use anyhow::{Context, Result};
use mavlink::dialects::common::MavResult;

use super::{CommandFailed, Supervisor};
use crate::link::messages::Command;

/// How often a request is made, how long an attempt waits for its answer, and how long to back
/// off after an unconfirmed one.
#[derive(Clone, Copy, Debug)]
pub(super) struct Patience {
    /// Attempts at most.
    pub(super) attempts: u32,
    /// How long an attempt waits for its answer.
    pub(super) per_attempt: Duration,
    /// Wait after an unconfirmed attempt (still watching for the confirmation); zero: none.
    pub(super) backoff: Duration,
}

impl Patience {
    /// The same patience with `attempts` attempts (a best-effort request makes one).
    pub(super) fn with_attempts(self, attempts: u32) -> Patience {
        Patience { attempts, ..self }
    }
}

/// How a retried request ended, short of an interrupt.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Retried {
    /// Confirmed at this attempt (1-based).
    Confirmed(u32),
    /// Never confirmed in this many attempts: the caller says what that means.
    Exhausted(u32),
}

/// One request retried by [`Supervisor::retry`]: what an attempt sends and how its answer is
/// recognised.
pub(super) trait Request {
    /// What an attempt remembers from its sending (the COMMAND_ACK count, for a command), so
    /// that only answers to it count.
    type Sent;

    /// Send one attempt.
    fn send(&mut self, s: &mut Supervisor) -> Self::Sent;

    /// Whether the request is fulfilled. `sent` is the attempt being waited for, or `None` in
    /// the back-off after one (when only an effect, no answer, can confirm it).
    fn confirmed(&self, s: &Supervisor, sent: Option<&Self::Sent>) -> bool;

    /// Whether attempt `sent` was answered with a refusal: the attempt ends early, unconfirmed.
    fn refused(&self, _s: &Supervisor, _sent: &Self::Sent) -> bool {
        false
    }

    /// Attempt `attempt` ended unconfirmed: say why (a log line), remember what the failure
    /// needs.
    fn missed(&mut self, _s: &Supervisor, _sent: &Self::Sent, _attempt: u32) {}
}

impl Supervisor {
    /// Requests confirmed by one answer (COMMAND_ACK, PARAM_VALUE): `link.command_retries`
    /// attempts of `link.command_timeout_ms`, no back-off.
    pub(super) fn acked(&self) -> Patience {
        Patience {
            attempts: self.shared.cfg.link.command_retries,
            per_attempt: self.cmd_timeout(),
            backoff: Duration::ZERO,
        }
    }

    /// Commands confirmed in HEARTBEAT (1 Hz): at least 1.5 heartbeat periods per attempt.
    pub(super) fn seen_in_heartbeat(&self, backoff: bool) -> Patience {
        Patience {
            attempts: self.shared.cfg.link.command_retries,
            per_attempt: self.cmd_timeout().max(self.wall(1.5)),
            backoff: if backoff {
                self.cmd_timeout() / 2
            } else {
                Duration::ZERO
            },
        }
    }

    /// Make `req` until it is confirmed, at most `patience.attempts` times: an attempt ends
    /// when confirmed, when refused, or after `patience.per_attempt`; an unconfirmed one is
    /// followed by `patience.backoff`. An interrupt ends it as an error, with `what` as its
    /// context; running out of attempts is [`Retried::Exhausted`].
    pub(super) async fn retry<R: Request>(
        &mut self,
        what: &str,
        patience: Patience,
        req: &mut R,
    ) -> Result<Retried> {
        for attempt in 1..=patience.attempts {
            let sent = req.send(self);
            self.wait(patience.per_attempt, |s| {
                req.confirmed(s, Some(&sent)) || req.refused(s, &sent)
            })
            .await
            .context(what.to_string())?;
            if req.confirmed(self, Some(&sent)) {
                return Ok(Retried::Confirmed(attempt));
            }
            req.missed(self, &sent, attempt);
            if self.back_off(what, patience.backoff, req).await? {
                return Ok(Retried::Confirmed(attempt));
            }
        }
        Ok(Retried::Exhausted(patience.attempts))
    }

    /// The back-off after an unconfirmed attempt (none when `backoff` is zero), still watching
    /// for `req`'s effect: a mode change may show after the attempt's answer timed out.
    /// `Ok(true)` if it was confirmed meanwhile.
    async fn back_off<R: Request>(
        &mut self,
        what: &str,
        backoff: Duration,
        req: &R,
    ) -> Result<bool> {
        if backoff.is_zero() {
            return Ok(false);
        }
        self.wait(backoff, |s| req.confirmed(s, None))
            .await
            .context(what.to_string())?;
        Ok(req.confirmed(self, None))
    }

    /// Send `cmd` until `confirmed` holds (given the supervisor and the autopilot's answer to
    /// this attempt, if any), with [`Self::retry`]'s `patience`; an answer that is `refused`
    /// ends its attempt. `Ok(attempts)`; else [`CommandFailed`] (or the interrupt that cut it
    /// short).
    pub(super) async fn command_until(
        &mut self,
        what: &str,
        cmd: Command,
        patience: Patience,
        confirmed: impl Fn(&Supervisor, Option<MavResult>) -> bool,
        refused: impl Fn(MavResult) -> bool,
    ) -> Result<u32> {
        let mut req = CommandRequest {
            what,
            cmd,
            confirmed,
            refused,
            last_refusal: None,
        };
        match self.retry(what, patience, &mut req).await? {
            Retried::Confirmed(attempts) => Ok(attempts),
            Retried::Exhausted(attempts) => Err(req.failure(attempts).into()),
        }
    }
}

/// A command retried by [`Supervisor::command_until`].
struct CommandRequest<'a, C, F> {
    /// What is asked (log lines, the failure).
    what: &'a str,
    cmd: Command,
    confirmed: C,
    refused: F,
    /// The latest refusal, quoted by the failure.
    last_refusal: Option<MavResult>,
}

impl<C, F> CommandRequest<'_, C, F> {
    /// The command's id, as COMMAND_ACK names it.
    fn id(&self) -> u32 {
        self.cmd.id() as u32
    }

    /// The failure after `attempts` unconfirmed attempts: refused if its last answer was a
    /// refusal.
    fn failure(&self, attempts: u32) -> CommandFailed {
        let what = self.what.to_string();
        match self.last_refusal {
            Some(result) => CommandFailed::Refused {
                what,
                result,
                attempts,
            },
            None => CommandFailed::Unconfirmed { what, attempts },
        }
    }
}

impl<C, F> Request for CommandRequest<'_, C, F>
where
    C: Fn(&Supervisor, Option<MavResult>) -> bool,
    F: Fn(MavResult) -> bool,
{
    /// The COMMAND_ACK count when the attempt was sent.
    type Sent = u64;

    fn send(&mut self, s: &mut Supervisor) -> u64 {
        let seq0 = s.ack_seq;
        s.shared.send(self.cmd.message(s.target()));
        seq0
    }

    fn confirmed(&self, s: &Supervisor, sent: Option<&u64>) -> bool {
        let ack = sent.and_then(|&seq0| s.ack_since(self.id(), seq0));
        (self.confirmed)(s, ack)
    }

    fn refused(&self, s: &Supervisor, &seq0: &u64) -> bool {
        s.ack_since(self.id(), seq0).is_some_and(&self.refused)
    }

    fn missed(&mut self, s: &Supervisor, &seq0: &u64, attempt: u32) {
        let what = self.what;
        match s.ack_since(self.id(), seq0) {
            Some(r) if (self.refused)(r) => {
                tracing::warn!(attempt, result = ?r, "{what} refused");
                self.last_refusal = Some(r);
            }
            _ => tracing::warn!(attempt, "{what}: not confirmed"),
        }
    }
}
