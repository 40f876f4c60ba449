//! The robot over zenoh: joint states from `/joint_states`, motion through a
//! FollowJointTrajectory action with explicit goal tolerances and goal_time_tolerance (the
//! controller's defaults check nothing), arrival confirmed on the joint states, and a cancel
//! when the goal runs late or the joint states go stale.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::watch;
use tokio::time::Instant;

use super::node::{Handle, Node};
use crate::action::{
    status, CancelGoalRequest, CancelGoalResponse, FjtGoal, GetResultRequest, GetResultResponse,
    GoalId, GoalInfo, JointTolerance, SendGoalRequest, SendGoalResponse,
};
use crate::msg::{
    Duration as RosDuration, JointState, JointTrajectory, JointTrajectoryPoint, Time,
};
use crate::{Error, Halted, MoveOutcome, Robot, Tolerances};

pub const SEND_GOAL: &str = "control_msgs/action/FollowJointTrajectory_SendGoal";
pub const GET_RESULT: &str = "control_msgs/action/FollowJointTrajectory_GetResult";
pub const CANCEL_GOAL: &str = "action_msgs/srv/CancelGoal";

/// Names of the robot's topics and action, and its time limits.
#[derive(Clone, Debug)]
pub struct RobotTopics {
    pub joint_states: String,
    /// e.g. `/joint_trajectory_controller/follow_joint_trajectory`.
    pub action: String,
    /// The joints goals are given for, in order.
    pub joints: Vec<String>,
    /// Joint states older than this count as stale (s).
    pub stale_after: f64,
    /// Time allowed for each service call (s).
    pub call_timeout: f64,
}

pub struct ZenohRobot {
    node: Arc<Node>,
    topics: RobotTopics,
    rx: watch::Receiver<JointState>,
    last: Arc<Mutex<Instant>>,
    goal: Mutex<Option<GoalId>>,
    next_id: Mutex<u64>,
    _sub: Handle,
}

fn goal_id(n: u64) -> GoalId {
    let mut id = [0u8; 16];
    id[..8].copy_from_slice(&n.to_le_bytes());
    id[8..].copy_from_slice(&(Time::now().nanos() as u64).to_le_bytes());
    id
}

impl ZenohRobot {
    pub async fn connect(node: Arc<Node>, topics: RobotTopics) -> Result<Self, Error> {
        let (tx, rx) = watch::channel(JointState::default());
        let last = Arc::new(Mutex::new(Instant::now()));
        let l = last.clone();
        let sub = node
            .subscribe::<JointState>(&topics.joint_states, move |js| {
                *l.lock().expect("stamp lock") = Instant::now();
                tx.send_replace(js);
            })
            .await?;
        Ok(Self {
            node,
            topics,
            rx,
            last,
            goal: Mutex::new(None),
            next_id: Mutex::new(1),
            _sub: sub,
        })
    }

    /// Waits until joint states arrive (with every configured joint) or `timeout` passes.
    pub async fn wait_for_state(&self, timeout: Duration) -> Result<JointState, Error> {
        let mut rx = self.rx.clone();
        let end = Instant::now() + timeout;
        loop {
            {
                let js = rx.borrow_and_update();
                if self.positions(&js).is_some() {
                    return Ok(js.clone());
                }
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() || tokio::time::timeout(left, rx.changed()).await.is_err() {
                return Err(Error::Other(format!(
                    "no joint states with joints {:?} on `{}` within {:.1} s",
                    self.topics.joints,
                    self.topics.joint_states,
                    timeout.as_secs_f64()
                )));
            }
        }
    }

    /// The configured joints' positions in a joint state (matched by name).
    fn positions(&self, js: &JointState) -> Option<Vec<f64>> {
        js.positions_of(&self.topics.joints)
    }

    fn stale(&self) -> bool {
        self.last
            .lock()
            .expect("stamp lock")
            .elapsed()
            .as_secs_f64()
            > self.topics.stale_after
    }

    fn action(&self, s: &str) -> String {
        format!("{}/_action/{s}", self.topics.action.trim_end_matches('/'))
    }

    /// Cancels goal `id` (all goals for the zero id); what the controller said it did.
    async fn cancel(&self, id: GoalId) -> Result<Halted, Error> {
        let req = CancelGoalRequest {
            goal_info: GoalInfo {
                goal_id: id,
                stamp: Time::default(),
            },
        };
        let t = Duration::from_secs_f64(self.topics.call_timeout);
        let r: CancelGoalResponse = self
            .node
            .call(&self.action("cancel_goal"), CANCEL_GOAL, &req, t)
            .await?;
        // action_msgs/srv/CancelGoal: 0 none (goals_canceling lists them), 1 rejected,
        // 2 unknown goal id, 3 goal already terminated.
        match r.return_code {
            0 if !r.goals_canceling.is_empty() => Ok(Halted::Stopped),
            0 | 2 | 3 => Ok(Halted::Idle),
            c => Err(Error::Other(format!(
                "`{}` rejected the cancel (return code {c})",
                self.action("cancel_goal")
            ))),
        }
    }

    /// Cancels and reports why, for every way a move ends early; a cancel that fails is said,
    /// since the robot may then still be moving.
    async fn abort(&self, id: GoalId, why: String) -> Result<MoveOutcome, Error> {
        match self.cancel(id).await {
            Ok(_) => Ok(MoveOutcome::Aborted(why)),
            Err(e) => {
                tracing::error!("cancelling the goal after `{why}` failed: {e}");
                Ok(MoveOutcome::Aborted(format!(
                    "{why}; cancel failed: {e}; the robot may still be moving"
                )))
            }
        }
    }
}

impl Robot for ZenohRobot {
    fn joint_names(&self) -> Vec<String> {
        self.topics.joints.clone()
    }

    fn joint_states(&self) -> watch::Receiver<JointState> {
        self.rx.clone()
    }

    async fn move_to(
        &self,
        goal: &[f64],
        duration: Duration,
        tolerances: &Tolerances,
    ) -> Result<MoveOutcome, Error> {
        let names = &self.topics.joints;
        if goal.len() != names.len() || goal.iter().any(|v| !v.is_finite()) {
            return Err(Error::Other(format!(
                "goal {goal:?} does not give one finite value for each of {names:?}"
            )));
        }
        if self.stale() {
            return Err(Error::Other(format!(
                "joint states on `{}` are stale: not moving",
                self.topics.joint_states
            )));
        }
        let id = {
            let mut n = self.next_id.lock().expect("id lock");
            *n += 1;
            goal_id(*n)
        };
        let fjt = FjtGoal {
            trajectory: JointTrajectory {
                joint_names: names.clone(),
                points: vec![JointTrajectoryPoint {
                    positions: goal.to_vec(),
                    velocities: vec![0.0; goal.len()],
                    time_from_start: RosDuration::from_secs_f64(duration.as_secs_f64()),
                    ..Default::default()
                }],
                ..Default::default()
            },
            goal_tolerance: names
                .iter()
                .map(|n| JointTolerance {
                    name: n.clone(),
                    position: tolerances.position,
                    ..Default::default()
                })
                .collect(),
            goal_time_tolerance: RosDuration::from_secs_f64(tolerances.goal_time),
            ..Default::default()
        };
        let t = Duration::from_secs_f64(self.topics.call_timeout);
        let resp: SendGoalResponse = self
            .node
            .call(
                &self.action("send_goal"),
                SEND_GOAL,
                &SendGoalRequest {
                    goal_id: id,
                    goal: fjt,
                },
                t,
            )
            .await?;
        if !resp.accepted {
            return Ok(MoveOutcome::Aborted(
                "the controller rejected the goal".into(),
            ));
        }
        *self.goal.lock().expect("goal lock") = Some(id);
        let limit = duration + Duration::from_secs_f64(tolerances.goal_time);
        let node = self.node.clone();
        let get_result = self.action("get_result");
        let wait = limit + Duration::from_secs(2);
        let mut result = Box::pin(async move {
            node.call::<_, GetResultResponse>(
                &get_result,
                GET_RESULT,
                &GetResultRequest { goal_id: id },
                wait,
            )
            .await
        });
        let start = Instant::now();
        let outcome = loop {
            tokio::select! {
                r = &mut result => break r,
                _ = tokio::time::sleep(Duration::from_millis(50)) => {
                    if self.stale() {
                        return self.abort(id, format!(
                            "joint states on `{}` went stale during the move", self.topics.joint_states)).await;
                    }
                    if start.elapsed() > limit + Duration::from_millis(500) {
                        // Timed out; unless the cancel failed, which matters more.
                        return match self.abort(id, "timed out".into()).await? {
                            MoveOutcome::Aborted(why) if why != "timed out" => {
                                Ok(MoveOutcome::Aborted(why))
                            }
                            _ => Ok(MoveOutcome::TimedOut),
                        };
                    }
                }
            }
        };
        *self.goal.lock().expect("goal lock") = None;
        let r = match outcome {
            Ok(r) => r,
            Err(e) => return self.abort(id, format!("no result: {e}")).await,
        };
        match r.status {
            status::SUCCEEDED => {}
            status::CANCELED => return Ok(MoveOutcome::Aborted("the goal was cancelled".into())),
            s => {
                return Ok(MoveOutcome::Aborted(format!(
                    "the controller ended the goal with status {s}, error {} `{}`",
                    r.result.error_code, r.result.error_string
                )))
            }
        }
        // The controller's word is not enough: the measured joints must be there.
        let mut rx = self.rx.clone();
        let end = Instant::now() + Duration::from_secs(1);
        loop {
            let off = {
                let js = rx.borrow_and_update();
                self.positions(&js).map(|q| {
                    q.iter()
                        .zip(goal)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max)
                })
            };
            if self.stale() {
                return Ok(MoveOutcome::Aborted(format!(
                    "joint states on `{}` went stale: arrival cannot be confirmed",
                    self.topics.joint_states
                )));
            }
            match off {
                Some(o) if o <= tolerances.position => return Ok(MoveOutcome::Reached),
                _ if Instant::now() >= end => {
                    return Ok(MoveOutcome::Aborted(format!(
                        "the controller reported success but the joint states are {} from the goal",
                        off.map(|o| format!("{o:.4}"))
                            .unwrap_or_else(|| "missing".into())
                    )))
                }
                _ => {
                    let _ = tokio::time::timeout(Duration::from_millis(100), rx.changed()).await;
                }
            }
        }
    }

    async fn stop(&self) -> Result<Halted, Error> {
        // A zero goal id with a zero stamp cancels every goal of the action server.
        let id = self
            .goal
            .lock()
            .expect("goal lock")
            .take()
            .unwrap_or([0; 16]);
        self.cancel(id).await
    }
}
