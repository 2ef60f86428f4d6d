//! The derived tables: each event's rows, keyed by the event and an
//! ordinal and written with `INSERT OR REPLACE` after the event is handled,
//! read back for export and the dashboard, and counted for the summary.

use std::collections::BTreeMap;

use rusqlite::{OptionalExtension, params};
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{
    AlarmRow, BreathRow, BreathVerdict, DecisionRow, DeviceCommandRow, EvaluationRow, Journal,
    JournalError, JournalSummary, ProposalRow, Table, encode, finite, from_i64, non_empty, to_i64,
};

impl Journal {
    pub(super) fn ordinal(&mut self, table: Table, event_seq: u64) -> Result<u64, JournalError> {
        self.writable()?;
        let last = self.next_seq - 1;
        if event_seq == 0 || event_seq > last {
            return Err(JournalError::UnknownEvent {
                table: table.name(),
                event_seq,
                last,
            });
        }
        let cursor = &mut self.cursors[table as usize];
        if cursor.0 == event_seq {
            cursor.1 += 1;
        } else {
            *cursor = (event_seq, 0);
        }
        Ok(cursor.1)
    }

    pub(super) fn insert(
        &self,
        sql: &'static str,
        params: impl rusqlite::Params,
        context: &'static str,
    ) -> Result<(), JournalError> {
        self.conn
            .prepare_cached(sql)
            .and_then(|mut stmt| stmt.execute(params))
            .map(|_| ())
            .map_err(self.sql(context))
    }

    /// Record how a breath was handled.
    ///
    /// # Errors
    /// [`JournalError::UnknownEvent`], [`JournalError::NonFinite`],
    /// [`JournalError::Encode`], [`JournalError::Sqlite`].
    pub fn record_breath<P: Serialize>(&mut self, row: &BreathRow<P>) -> Result<(), JournalError> {
        finite("breath session_time_s", row.session_time_s)?;
        let payload = encode("breath", &row.payload)?;
        let ordinal = self.ordinal(Table::Breaths, row.event_seq)?;
        let (accepted, reason) = match &row.verdict {
            BreathVerdict::Accepted => (true, None),
            BreathVerdict::Rejected { reason } => (false, Some(reason.as_str())),
        };
        self.insert(
            "INSERT OR REPLACE INTO breaths (event_seq, ordinal, session_time_s, evaluation, accepted, reason, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.evaluation.map(to_i64),
                accepted,
                reason,
                payload
            ],
            "recording a breath",
        )
    }

    /// Record a stopping decision.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_decision<P: Serialize>(
        &mut self,
        row: &DecisionRow<P>,
    ) -> Result<(), JournalError> {
        finite("decision session_time_s", row.session_time_s)?;
        let payload = encode("decision", &row.payload)?;
        let ordinal = self.ordinal(Table::Decisions, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO decisions (event_seq, ordinal, session_time_s, evaluation, stop, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                to_i64(row.evaluation),
                row.stop,
                payload
            ],
            "recording a decision",
        )
    }

    /// Record a finished evaluation.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_evaluation<P: Serialize>(
        &mut self,
        row: &EvaluationRow<P>,
    ) -> Result<(), JournalError> {
        finite("evaluation start_s", row.start_s)?;
        finite("evaluation end_s", row.end_s)?;
        let payload = encode("evaluation", &row.payload)?;
        let ordinal = self.ordinal(Table::Evaluations, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO evaluations (event_seq, ordinal, evaluation, start_s, end_s, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                to_i64(row.evaluation),
                row.start_s,
                row.end_s,
                payload
            ],
            "recording an evaluation",
        )
    }

    /// Record a proposal.
    ///
    /// # Errors
    /// As [`Journal::record_breath`]; [`JournalError::Empty`] for an empty proposer.
    pub fn record_proposal<P: Serialize>(
        &mut self,
        row: &ProposalRow<P>,
    ) -> Result<(), JournalError> {
        finite("proposal session_time_s", row.session_time_s)?;
        non_empty("proposer", &row.proposer)?;
        let payload = encode("proposal", &row.payload)?;
        let ordinal = self.ordinal(Table::Proposals, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO proposals (event_seq, ordinal, session_time_s, evaluation, proposer, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.evaluation.map(to_i64),
                row.proposer,
                payload
            ],
            "recording a proposal",
        )
    }

    /// Record a device command and its outcome.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_device_command<P: Serialize>(
        &mut self,
        row: &DeviceCommandRow<P>,
    ) -> Result<(), JournalError> {
        finite("device command session_time_s", row.session_time_s)?;
        let payload = encode("device command", &row.payload)?;
        let ordinal = self.ordinal(Table::DeviceCommands, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO device_commands (event_seq, ordinal, session_time_s, delivered, payload) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.delivered,
                payload
            ],
            "recording a device command",
        )
    }

    /// Record an alarm.
    ///
    /// # Errors
    /// As [`Journal::record_breath`]; [`JournalError::Empty`] for an empty kind.
    pub fn record_alarm<P: Serialize>(&mut self, row: &AlarmRow<P>) -> Result<(), JournalError> {
        finite("alarm session_time_s", row.session_time_s)?;
        non_empty("alarm kind", &row.kind)?;
        let payload = encode("alarm", &row.payload)?;
        let ordinal = self.ordinal(Table::Alarms, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO alarms (event_seq, ordinal, session_time_s, kind, message, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.kind,
                row.message,
                payload
            ],
            "recording an alarm",
        )
    }

    /// Record (or replace) the session's final summary.
    ///
    /// # Errors
    /// [`JournalError::UnknownEvent`], [`JournalError::Encode`], [`JournalError::Sqlite`].
    pub fn record_session_summary<S: Serialize + ?Sized>(
        &mut self,
        event_seq: u64,
        summary: &S,
    ) -> Result<(), JournalError> {
        self.writable()?;
        let last = self.next_seq - 1;
        if event_seq == 0 || event_seq > last {
            return Err(JournalError::UnknownEvent {
                table: "session_summary",
                event_seq,
                last,
            });
        }
        let payload = encode("session summary", summary)?;
        self.insert(
            "INSERT OR REPLACE INTO session_summary (id, event_seq, payload) VALUES (1, ?1, ?2)",
            params![to_i64(event_seq), payload],
            "recording the session summary",
        )
    }

    /// The session's final summary, if one was recorded.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn session_summary<S: DeserializeOwned>(&self) -> Result<Option<S>, JournalError> {
        let row: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT event_seq, payload FROM session_summary WHERE id = 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(self.sql("reading the session summary"))?;
        row.map(|(seq, payload)| {
            serde_json::from_str(&payload).map_err(|source| JournalError::Decode {
                table: "session_summary",
                seq: from_i64(seq),
                source,
            })
        })
        .transpose()
    }

    pub(super) fn read_rows<T, P: DeserializeOwned>(
        &self,
        table: &'static str,
        sql: &'static str,
        build: impl Fn(&rusqlite::Row<'_>) -> rusqlite::Result<(u64, String, Box<dyn FnOnce(P) -> T>)>,
    ) -> Result<Vec<T>, JournalError> {
        let mut stmt = self
            .conn
            .prepare_cached(sql)
            .map_err(self.sql("reading rows"))?;
        let mut rows = stmt.query([]).map_err(self.sql("reading rows"))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next().map_err(self.sql("reading rows"))? {
            let (seq, payload, make) = build(row).map_err(self.sql("reading rows"))?;
            let payload: P = serde_json::from_str(&payload)
                .map_err(|source| JournalError::Decode { table, seq, source })?;
            out.push(make(payload));
        }
        Ok(out)
    }

    /// All breath rows in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn breaths<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<BreathRow<P>>, JournalError> {
        self.read_rows(
            "breaths",
            "SELECT event_seq, session_time_s, evaluation, accepted, reason, payload FROM breaths ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = r.get::<_, Option<i64>>(2)?.map(from_i64);
                let accepted: bool = r.get(3)?;
                let reason: Option<String> = r.get(4)?;
                let verdict = if accepted {
                    BreathVerdict::Accepted
                } else {
                    BreathVerdict::Rejected {
                        reason: reason.unwrap_or_default(),
                    }
                };
                Ok((
                    event_seq,
                    r.get(5)?,
                    Box::new(move |payload| BreathRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        verdict,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All decisions in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn decisions<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<DecisionRow<P>>, JournalError> {
        self.read_rows(
            "decisions",
            "SELECT event_seq, session_time_s, evaluation, stop, payload FROM decisions ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = from_i64(r.get(2)?);
                let stop: bool = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| DecisionRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        stop,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All finished evaluations, ordered by evaluation index.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn evaluations<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<EvaluationRow<P>>, JournalError> {
        self.read_rows(
            "evaluations",
            "SELECT event_seq, evaluation, start_s, end_s, payload FROM evaluations ORDER BY evaluation, event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let evaluation = from_i64(r.get(1)?);
                let start_s: f64 = r.get(2)?;
                let end_s: f64 = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| EvaluationRow {
                        event_seq,
                        evaluation,
                        start_s,
                        end_s,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All proposals in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn proposals<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<ProposalRow<P>>, JournalError> {
        self.read_rows(
            "proposals",
            "SELECT event_seq, session_time_s, evaluation, proposer, payload FROM proposals ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = r.get::<_, Option<i64>>(2)?.map(from_i64);
                let proposer: String = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| ProposalRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        proposer,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All device commands in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn device_commands<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<DeviceCommandRow<P>>, JournalError> {
        self.read_rows(
            "device_commands",
            "SELECT event_seq, session_time_s, delivered, payload FROM device_commands ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let delivered: bool = r.get(2)?;
                Ok((
                    event_seq,
                    r.get(3)?,
                    Box::new(move |payload| DeviceCommandRow {
                        event_seq,
                        session_time_s,
                        delivered,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All alarms in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn alarms<P: DeserializeOwned + 'static>(&self) -> Result<Vec<AlarmRow<P>>, JournalError> {
        self.read_rows(
            "alarms",
            "SELECT event_seq, session_time_s, kind, message, payload FROM alarms ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let kind: String = r.get(2)?;
                let message: String = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| AlarmRow {
                        event_seq,
                        session_time_s,
                        kind,
                        message,
                        payload,
                    }),
                ))
            },
        )
    }

    pub(super) fn grouped(&self, sql: &'static str) -> Result<BTreeMap<String, u64>, JournalError> {
        let mut stmt = self
            .conn
            .prepare_cached(sql)
            .map_err(self.sql("summarising"))?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?)))
            .map_err(self.sql("summarising"))?;
        let mut out = BTreeMap::new();
        for row in rows {
            let (key, count) = row.map_err(self.sql("summarising"))?;
            out.insert(key, from_i64(count));
        }
        Ok(out)
    }

    pub(super) fn count(&self, sql: &'static str) -> Result<u64, JournalError> {
        self.conn
            .query_row(sql, [], |r| r.get::<_, i64>(0))
            .map(from_i64)
            .map_err(self.sql("summarising"))
    }

    /// Counts over the whole journal.
    ///
    /// # Errors
    /// [`JournalError::Sqlite`], [`JournalError::Decode`] (session summary).
    pub fn summary(&self) -> Result<JournalSummary, JournalError> {
        let (first_time_s, last_time_s): (Option<f64>, Option<f64>) = self
            .conn
            .query_row(
                "SELECT (SELECT session_time_s FROM events ORDER BY seq ASC LIMIT 1), (SELECT session_time_s FROM events ORDER BY seq DESC LIMIT 1)",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .map_err(self.sql("summarising"))?;
        Ok(JournalSummary {
            info: self.info.clone(),
            events: self.count("SELECT count(*) FROM events")?,
            events_by_kind: self.grouped("SELECT kind, count(*) FROM events GROUP BY kind")?,
            first_time_s,
            last_time_s,
            breaths_accepted: self.count("SELECT count(*) FROM breaths WHERE accepted")?,
            breaths_rejected: self.count("SELECT count(*) FROM breaths WHERE NOT accepted")?,
            rejected_by_reason: self.grouped(
                "SELECT coalesce(reason, ''), count(*) FROM breaths WHERE NOT accepted GROUP BY reason",
            )?,
            decisions: self.count("SELECT count(*) FROM decisions")?,
            evaluations: self.count("SELECT count(*) FROM evaluations")?,
            proposals_by_proposer: self
                .grouped("SELECT proposer, count(*) FROM proposals GROUP BY proposer")?,
            device_commands_sent: self
                .count("SELECT count(*) FROM device_commands WHERE delivered")?,
            device_commands_failed: self
                .count("SELECT count(*) FROM device_commands WHERE NOT delivered")?,
            alarms_by_kind: self.grouped("SELECT kind, count(*) FROM alarms GROUP BY kind")?,
            session: self.session_summary()?,
        })
    }
}
