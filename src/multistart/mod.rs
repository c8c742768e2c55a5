//! The multi-start corrector (`--method multistart`, beyond the paper): the robust corrector
//! run to convergence from several starting hypotheses, the best kept, then a truncated
//! least-squares (TLS) point-to-plane refinement against the model's denser samples; where the
//! caller has the depth image, a cascade and depth-checked alternates on top.
//!
//! Why (measured, docs/RESULTS.md "Beyond the paper"): with the authors' stopping rule the
//! corrector stops after ~60 iterations, far from its optimum; run to convergence, its failures
//! are wrong local minima 18–50° away from the truth; and its accuracy at the optimum is
//! limited by the 1000 dense samples (≈ 0.05·D apart on the bundled models) its point term
//! measures distances to. So:
//!
//! 1. **Hypotheses.** ỹ and ỹ rotated about its centroid by ±α about each camera axis, for
//!    each α of [`MultistartParams::angles_deg`] (13 starts with the default 30° and 60°).
//! 2. **Probe.** Each start runs the corrector on an evenly strided subsample of at most
//!    [`MultistartParams::probe_points`] points, with momentum 0.9 and the relative stopping
//!    rule, for [`MultistartParams::screen_iterations`]; the [`MultistartParams::keep`] best
//!    by objective F continue from their keypoints for [`MultistartParams::probe_iterations`];
//!    the lowest F wins (ties: the lower index, so ỹ first). F depends only on the corrected
//!    keypoints and the points, so the starts are comparable. The defaults run one round of 60
//!    iterations (`keep` = 1, no second round): pruning to the 3 best after 15 iterations
//!    cost about as much on 640×480 views and lost 1.4 points of accuracy.
//! 3. **Converge.** The winner's corrected keypoints restart the corrector on an evenly strided
//!    subsample of at most [`MultistartParams::refine_points`] = 2000 points with a tighter
//!    truncation ([`MultistartParams::refine_c_bar`]) until F stops changing.
//! 4. **TLS refinement** ([`crate::corrector::refine`]), on at most
//!    [`MultistartParams::tls_points`] = 4000 points (strided): each observed point within
//!    [`MultistartParams::tls_c`]·D of the 4000 certificate samples pairs with its nearest one;
//!    by default ([`MultistartParams::tls_plane`]) a Gauss–Newton step on the distances along
//!    the normals of the samples' triangles ([`crate::corrector::refine::tls_step_plane`]),
//!    else the Kabsch fit of the pairs ([`crate::corrector::refine::tls_step`]), repeated until
//!    the pose stops moving ([`starts::settled`]) or [`MultistartParams::tls_iterations`].
//!    A point whose nearest sample faces away from the camera at the current pose, and that
//!    lies off it mostly along its normal ([`MultistartParams::tls_back_facing`],
//!    [`MultistartParams::tls_back_facing_along`]), is left unpaired: the sensor cannot see
//!    that surface, so the point belongs to the one in front. On a thin wall (the bundled mug's is
//!    3–6 mm) depth noise pushes points past the wall's middle, where the nearest sample is
//!    on the inside; paired with it, they pulled the pose about 0.02·D along the view and the
//!    depth certificate passed 20% of the mug's results started from the true pose (98% of
//!    the true poses pass); unpaired, 95% (docs/SELF_TRAINING.md, "The thin-wall bias").
//! 5. **Pose check** (where the caller has evidence the objective does not see; the pipeline
//!    passes the depth certificate against the depth image). The objective alone cannot pick
//!    the right basin when a wrong pose fits the visible surface better than the true one (the
//!    remaining failures of steps 1–4 on partial views). So a winner that fails the check has
//!    its other hypotheses (one per basin: [`starts::distinct_starts`]) scored against the evidence at
//!    a looser tolerance ([`MultistartParams::score_eps`]); the
//!    [`MultistartParams::alternates`] best go through steps 3–4 and the first that passes the
//!    check replaces the winner (the winner stays when none does). Ranking alternates by the
//!    probe objective instead needed all 12 to recover the same failures (their true basin
//!    ranked 1st–9th), at three times the cost. With a check and
//!    [`MultistartParams::cascade`] (the default), ỹ's own start goes through steps 3–4 first
//!    and only the instances whose result fails the check run the full search.
//! 6. **Near-symmetric turns** (with a pose check and [`MultistartParams::turns`] > 0; off by
//!    default, on in `certipose.selftrain`): a model that a turn about one of its own axes
//!    moves by little ([`crate::model::turns`]: the mug about its axis, the handle alone
//!    moving) leaves the corrector where its start was turned, and the check passes the turned
//!    pose too; so the result is turned by each such turn, each turned pose runs steps 2–4 as
//!    ỹ does, and the turn the check passes with the best agreement (`frac3d · ratio2d`)
//!    replaces the result where it agrees better by more than
//!    [`MultistartParams::turn_margin`]. Started from the sim-trained estimators' keypoints
//!    on the self-training experiment's mugs, this raised the AUC of ADD-S from 78.3 to 82.0
//!    and its share within 0.01·D from 11.5% to 28.0% (docs/SELF_TRAINING.md).
//!
//! Every stage is a batch on the backend (corrector and nearest-neighbour kernels on the GPU,
//! their twins on the CPU), so both backends run the same algorithm. The files: [`params`]
//! (the settings and each stage's corrector parameters), [`starts`] (hypotheses, selection,
//! distinctness, convergence), [`driver`] (the stages as backend batches, the cascade and the
//! alternates). What was tried and not kept (flips by 180°, a preference for ỹ within a margin of the best objective) is in
//! docs/RESULTS.md.

pub mod driver;
pub mod params;
pub mod starts;

pub use driver::{correct_multistart, correct_multistart_checked, PoseCheck};
pub use params::MultistartParams;
