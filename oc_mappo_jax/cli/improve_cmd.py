"""`oc-mappo improve`: expert iteration. The actor of a trained MAPPO run (--run) learns, round
after round, the rollout algorithm flown over itself: each round flies the student (or, with
--beta, a DAgger mix of student and teacher) over --episodes scenarios drawn from the run's
scenario space, labels every visited state with the teacher's joint action (the rollout to the
end over the round's student: --teacher end, every joint action, or end-by-agent, the UAVs in
turn), and trains the actor for --epochs passes of per-UAV cross-entropy toward them: by default
soft targets anchored to the round's starting student, softmax(Q / --tau + --anchor log pi_0), Q
the teacher's scores of each UAV's 3 actions (docs/learning.md measured why); --tau 0: the
teacher's joint actions, hard.

After every round, on the space's validation set (its evaluation scenarios where it has none), a
line in metrics.jsonl and on stderr: the student's P (argmax), the teacher's P, the agreement
(the fraction of the student's visited states where its argmax joint action is the teacher's,
overall and per UAV) and the round's wall time. --out becomes a run directory like train's
(config.json, metrics.jsonl, checkpoints every round, summary.json last), read by `eval --run`,
`export` and load_policy; `--resume DIR` continues it bit for bit (give a larger --rounds to go on).
A round that lowers the validation P is undone (the student stays as it was; --keep-worse keeps
it), so the student the run ends with is never below the one it started from on that set.
The ablation that clones a fixed teacher from scratch: --checkpoint fresh --teacher-over source
(the rollout over the --run's own policy labels every round, and a new network learns it).
"""

from __future__ import annotations

from ..agents.distill import STARTS, TEACHERS, TEACHERS_OVER, ImproveConfig
from ..env import SPACES
from .common import HelpFormatter

_D = ImproveConfig()  # the defaults --help states

def register(sub) -> None:
    p = sub.add_parser("improve", help="expert iteration: distil the rollout over a MAPPO run into its actor",
                       description=__doc__, formatter_class=HelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", metavar="TRAIN_DIR", help="the finished MAPPO run whose actor is improved (every member)")
    src.add_argument("--resume", metavar="DIR", help="continue the stopped improve run in DIR")
    p.add_argument("--out", default=None, help="run directory to create (must be new or empty)")
    p.add_argument("--rounds", type=int, default=None, help=f"rounds of fly, label, learn (default: {_D.rounds})")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"scenarios drawn from the run's space, flown per round and member (default: {_D.episodes})")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"passes over a round's labelled states (default: {_D.epochs})")
    p.add_argument("--minibatches", type=int, default=None, help=f"Adam steps per pass (default: {_D.minibatches})")
    p.add_argument("--teacher", choices=TEACHERS, default=None,
                   help="the rollout to the end over the student: every joint action (3^U rollouts a decision) or "
                        f"agent by agent (2 + 2U) (default: {_D.teacher})")
    p.add_argument("--beta", type=float, default=None,
                   help="DAgger's mix: the probability, per step, that the teacher's choice is flown instead of the "
                        f"student's (default: {_D.beta:g}: the student alone)")
    p.add_argument("--lr", type=float, default=None, help=f"Adam's learning rate (default: {_D.lr:g})")
    p.add_argument("--max-grad-norm", type=float, default=None,
                   help=f"global-norm gradient clipping, 0 for none (default: {_D.max_grad_norm:g})")
    p.add_argument("--critic-coef", type=float, default=None,
                   help="weight of the critic's regression on the discounted OC returns flown "
                        f"(default: {_D.critic_coef:g}: the critic is kept as it is)")
    p.add_argument("--min-gain", type=float, default=None,
                   help="learn the teacher's choice only where its rollout to the end scores at least this much above "
                        "the student's own action (the OC return's units), the student's own elsewhere; 2 rollouts "
                        f"more a state; hard labels only, with --tau 0 (default: {_D.min_gain:g}: always the "
                        "teacher's)")
    p.add_argument("--tau", type=float, default=None,
                   help="soft targets: each UAV learns softmax(Q / TAU) of the end-by-agent teacher's scores of its 3 "
                        f"actions instead of the teacher's choice; 0: the choice, hard (default: {_D.tau:g})")
    p.add_argument("--anchor", type=float, default=None,
                   help="with --tau: the soft targets are softmax(Q / TAU + ANCHOR log pi_0), pi_0 the round's "
                        f"starting student, so the student moves only as far as the gains pull it (default: "
                        f"{_D.anchor:g})")
    p.add_argument("--keep-worse", action="store_const", const=True, default=None,
                   help="keep a round's student even where it lowers the validation P (default: such a round is "
                        "undone, the student kept as it was, and metrics.jsonl says so in `undone`)")
    p.add_argument("--checkpoint", choices=STARTS, default=None,
                   help="where the student starts: the --run's actor of its last update or its best on the "
                        "validation set, or fresh: a new random initialisation of the run's networks (--seed), the "
                        f"ablation that clones a teacher from scratch (default: {_D.checkpoint})")
    p.add_argument("--teacher-over", choices=TEACHERS_OVER, default=None,
                   help="the policy the teacher rolls out: each round's student (expert iteration), or source: the "
                        "--run's own policy (its last actor, or its best with --checkpoint best), fixed over the "
                        f"rounds: cloning a fixed teacher (default: {_D.teacher_over})")
    p.add_argument("--valid-draws", type=int, default=None, metavar="N",
                   help="N scenarios drawn from the space (none of its evaluation set's) beside the validation set: "
                        "the student's P, which a round is kept or undone by, is over both (only its argmax flies "
                        "them, so they cost little); the teacher's P and the agreement stay on the set, and "
                        f"metrics.jsonl's valid_student_p_set holds the student's there (default: {_D.valid_draws})")
    p.add_argument("--seed", type=int, default=None, help=f"PRNG seed of the rounds (default: {_D.seed})")
    p.add_argument("--scenario-space", choices=sorted(SPACES), default=None,
                   help="the scenario space the rounds draw from and validate on, and the final report's evaluation "
                        "set (default: the run's own; e.g. anywhere for a generalist run)")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=run)


_FIELDS = ("rounds", "episodes", "epochs", "minibatches", "teacher", "beta", "lr", "max_grad_norm", "critic_coef",
           "min_gain", "tau", "anchor", "keep_worse", "seed", "scenario_space", "checkpoint", "teacher_over",
           "valid_draws")


def run(args) -> int:
    """An OSError (a full disk, a folder it may not write) is a one-line error, like bad input."""
    import dataclasses

    from ..training.improve import improve_run

    given = {f: getattr(args, f) for f in _FIELDS if getattr(args, f) is not None}
    if args.resume:
        if args.out and args.out != args.resume:
            raise ValueError("--resume: give the run directory once (--resume DIR), not a different --out")
        other = sorted(set(given) - {"rounds"})
        if other:
            raise ValueError(f"--resume: only --rounds can change on resume; the run's config.json fixes "
                             f"{', '.join('--' + f.replace('_', '-') for f in other)}")
        dataclasses.replace(ImproveConfig(), rounds=given.get("rounds", 1)).check()
        out, ic = args.resume, given
    else:
        if not args.out:
            raise ValueError("--out: required (the run directory to create)")
        out, ic = args.out, ImproveConfig(**given).check()  # bad flags fail before any JAX work
    summary = improve_run(None if args.resume else args.run, out, ic, resume=bool(args.resume),
                          progress=not args.no_progress)
    if not summary:
        return 0
    imp = summary["improve"]
    print(f"improved student (argmax): validation P {sum(imp['valid_student_p']) / len(imp['valid_student_p']):.4f}"
          f" (teacher {sum(imp['valid_teacher_p']) / len(imp['valid_teacher_p']):.4f}); evaluation set predicted "
          f"{summary['detection_prob_predicted']:.4f}, Monte Carlo {summary['detection_prob_monte_carlo']:.4f} +- "
          f"{summary['stderr']:.4f}; {summary['rounds']} rounds in {summary['wall_s']:.0f} s -> {out}")
    return 0
