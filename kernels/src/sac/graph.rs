//! The fused SAC update (docs/MODEL.md §7) as a task graph for [`crate::team`]: which
//! tasks one update has, in claim order, and what each waits for (the tasks
//! whose results it reads). `sac/mod.rs` says what each task computes.

use super::{steps, PIECES};
use crate::team::Deps;

/// The tasks of one update, in claim order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Task {
    /// Targets of a piece.
    Target(usize),
    /// Gradient of critic k over piece p.
    Critic(usize, usize),
    /// Reduce, Adam and transposed copy of critic k.
    CriticStep(usize),
    /// Critic loss and mean Q1 (before the actor tasks overwrite the outputs).
    CriticStats,
    /// Actor loss and its head gradient over a piece.
    ActorFront(usize),
    /// The head gradient back through the actor, over a piece.
    ActorBack(usize),
    /// Polyak step of target critic k.
    Polyak(usize),
    /// The caller's side job ([`super::update_with`]).
    Side,
    /// One part of the actor step ([`steps::ACTOR_STEP_TASKS`]).
    ActorStep(usize),
}

/// Number of tasks of one update.
const TASKS: usize = 5 * PIECES + 6 + steps::ACTOR_STEP_TASKS.len();

/// The update as a task graph (see [`crate::team::Member::graph`]): each
/// task waits only for the tasks whose results it reads.
pub(super) struct Tasks {
    list: [Task; TASKS],
    pub(super) len: usize,
}

impl Tasks {
    pub(super) fn new() -> Self {
        use Task::*;
        let mut list = [CriticStats; TASKS];
        let mut n = 0;
        let mut push = |t| {
            list[n] = t;
            n += 1;
        };
        (0..PIECES).for_each(|p| push(Target(p)));
        (0..2 * PIECES).for_each(|i| push(Critic(i / 2, i % 2)));
        (0..2).for_each(|k| push(CriticStep(k)));
        push(CriticStats);
        (0..PIECES).for_each(|p| push(ActorFront(p)));
        (0..PIECES).for_each(|p| push(ActorBack(p)));
        // Last before the actor steps: a member that runs out of actor
        // tasks takes it while the other finishes its own.
        push(Side);
        (0..steps::ACTOR_STEP_TASKS.len()).for_each(|j| push(ActorStep(j)));
        // Polyak reads only the stepped critics and nothing reads it within
        // the update: last, it fills the tail of whichever member finishes
        // the (unequal) actor steps first.
        (0..2).for_each(|k| push(Polyak(k)));
        debug_assert_eq!(n, TASKS);
        Self { list, len: n }
    }

    pub(super) fn kind(&self, i: usize) -> Task {
        self.list[i]
    }

    /// Indices of the tasks of `f`'s kind.
    fn find<'a>(&'a self, f: impl Fn(Task) -> bool + 'a) -> impl Iterator<Item = usize> + 'a {
        (0..self.len).filter(move |&i| f(self.list[i]))
    }

    /// What task `i` reads: targets, the piece's targets; critic steps and
    /// the loss, the critic gradients; actor fronts, the stepped critics (and
    /// the loss must have read the outputs they overwrite); an actor back,
    /// its piece's front; polyak, its stepped critic; actor steps, every
    /// actor back.
    pub(super) fn deps(&self, i: usize) -> Deps {
        use Task::*;
        match self.list[i] {
            Target(_) | Side => Deps::NONE,
            Critic(p, _) => Deps::of(self.find(|t| t == Target(p))),
            CriticStep(k) => Deps::of(self.find(|t| matches!(t, Critic(_, j) if j == k))),
            CriticStats => Deps::of(self.find(|t| matches!(t, Critic(..)))),
            ActorFront(_) => Deps::of(self.find(|t| matches!(t, CriticStep(_) | CriticStats))),
            ActorBack(p) => Deps::of(self.find(|t| t == ActorFront(p))),
            Polyak(k) => Deps::of(self.find(|t| t == CriticStep(k))),
            ActorStep(_) => Deps::of(self.find(|t| matches!(t, ActorBack(_)))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Prerequisites come earlier in claim order (so every wait is bounded),
    /// and the orderings the update relies on hold: a piece's critic tasks
    /// after its targets, the actor fronts after both critic steps and the
    /// loss, a piece's actor back after its front, polyak after its critic's
    /// step, the actor steps after every actor back.
    #[test]
    fn prerequisites_are_earlier_and_complete() {
        let g = Tasks::new();
        let deps = |i: usize| {
            let d = g.deps(i);
            (0..g.len).filter(|&j| d.contains(j)).collect::<Vec<_>>()
        };
        let all =
            |f: &dyn Fn(Task) -> bool| (0..g.len).filter(|&i| f(g.kind(i))).collect::<Vec<_>>();
        for i in 0..g.len {
            assert!(deps(i).iter().all(|&j| j < i), "task {i} {:?}", g.kind(i));
            let want = match g.kind(i) {
                Task::Target(_) | Task::Side => vec![],
                Task::Critic(p, _) => all(&|t| t == Task::Target(p)),
                Task::CriticStep(k) => all(&|t| matches!(t, Task::Critic(_, j) if j == k)),
                Task::CriticStats => all(&|t| matches!(t, Task::Critic(..))),
                Task::ActorFront(_) => {
                    all(&|t| matches!(t, Task::CriticStep(_) | Task::CriticStats))
                }
                Task::ActorBack(p) => all(&|t| t == Task::ActorFront(p)),
                Task::Polyak(k) => all(&|t| t == Task::CriticStep(k)),
                Task::ActorStep(_) => all(&|t| matches!(t, Task::ActorBack(_))),
            };
            assert_eq!(deps(i), want, "task {i} {:?}", g.kind(i));
        }
        assert_eq!(all(&|t| matches!(t, Task::Critic(..))).len(), 2 * PIECES);
        assert_eq!(all(&|t| t == Task::Side).len(), 1);
    }
}
