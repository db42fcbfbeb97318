"""Each loss against analytic velocity fields and an analytically advected SDF."""

import math

import pytest
import torch

from core import losses as L

torch.manual_seed(0)
N = 64


def _skew(w):
    wx, wy, wz = w
    return torch.tensor([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def _const(j):
    return j.expand(N, 3, 3).clone()


def _random_normals():
    n = torch.randn(N, 3)
    return n / n.norm(dim=1, keepdim=True)


def test_rigid_rotation_has_zero_divergence_distortion_and_stretching():
    jac = _const(_skew((0.3, -1.2, 0.7)))
    assert L.volume_loss(jac) == pytest.approx(0.0, abs=1e-7)
    assert L.distortion_loss(jac) == pytest.approx(0.0, abs=1e-7)
    assert L.stretching_loss(jac, _random_normals()) == pytest.approx(0.0, abs=1e-5)


def test_printed_stretching_formula_with_a_unit_step():
    """h = 1 is the paper's ‖P(∇Vᵀ∇V + ∇V + ∇Vᵀ)P‖_F, checked against a direct loop."""
    jac = torch.randn(N, 3, 3)
    normals = _random_normals()
    got = L.tangential_stretching(jac, normals, step=1.0)
    for i in range(N):
        p = torch.eye(3) - torch.outer(normals[i], normals[i])
        j = jac[i]
        ref = torch.linalg.norm(p @ (j.T @ j + j + j.T) @ p)
        assert got[i] == pytest.approx(float(ref), rel=1e-4)


def test_uniform_expansion_has_no_distortion_and_known_divergence():
    c = 0.4
    jac = _const(c * torch.eye(3))
    assert L.divergence(jac) == pytest.approx(torch.full((N,), 3 * c), rel=1e-6)
    assert L.volume_loss(jac) == pytest.approx(3 * c, rel=1e-6)
    assert L.distortion_loss(jac) == pytest.approx(0.0, abs=1e-7)


def test_shear_has_positive_distortion_of_known_size():
    g = 0.8
    jac = _const(torch.tensor([[0.0, g, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    # D has off-diagonal g/2: J2 = ½ tr D² − ⅙ (tr D)² = ½ · g²/2 = g²/4.
    assert L.distortion_loss(jac) == pytest.approx(g * g / 4, rel=1e-6)
    assert L.volume_loss(jac) == pytest.approx(0.0, abs=1e-7)


def test_stretching_ignores_motion_along_the_normal():
    jac = _const(torch.diag(torch.tensor([0.0, 0.0, 1.0])))  # V = (0, 0, z)
    normals = torch.tensor([[0.0, 0.0, 1.0]]).expand(N, 3)
    assert L.stretching_loss(jac, normals) == pytest.approx(0.0, abs=1e-5)
    tangent = torch.tensor([[1.0, 0.0, 0.0]]).expand(N, 3)
    assert L.stretching_loss(jac, tangent) == pytest.approx(2.0, rel=1e-4)


def _sphere_sdf_terms(centre_fn, radius_fn, velocity_fn, jac_fn, t):
    """φ, ∇φ, ∂tφ of φ(x, t) = |x − c(t)| − r(t) by autograd, with V and ∇V at x."""
    x = (torch.randn(N, 3) * 0.6).requires_grad_(True)
    tt = torch.tensor(t, requires_grad=True)
    phi = (x - centre_fn(tt)).norm(dim=1) - radius_fn(tt)
    gx, gt = torch.autograd.grad(phi.sum(), (x, tt), create_graph=False)
    # ∂tφ per point: differentiate each point separately through t.
    dt = torch.stack([torch.autograd.grad(
        (x[i] - centre_fn(tt)).norm() - radius_fn(tt), tt)[0] for i in range(N)])
    x = x.detach()
    return phi.detach(), gx, dt, velocity_fn(x), jac_fn(x)


def test_level_set_residual_vanishes_for_a_translating_sphere():
    v = torch.tensor([0.3, -0.2, 0.5])
    terms = _sphere_sdf_terms(lambda t: v * t, lambda t: 0.4 + 0 * t,
                              lambda x: v.expand(len(x), 3),
                              lambda x: torch.zeros(len(x), 3, 3), 0.7)
    assert L.level_set_residual(*terms, lam=1.0) == pytest.approx(0.0, abs=1e-10)


def test_level_set_residual_vanishes_for_an_expanding_sphere_only_with_the_r_term():
    """V = c·x scales a sphere: r(t) = r0·e^{ct}. The SDF stays an SDF only if λφR is there
    with the paper's sign, R = −⟨∇V n, n⟩."""
    c, r0 = 0.5, 0.3
    terms = _sphere_sdf_terms(lambda t: torch.zeros(3) * t, lambda t: r0 * torch.exp(c * t),
                              lambda x: c * x, lambda x: c * torch.eye(3).expand(len(x), 3, 3),
                              0.4)
    assert L.level_set_residual(*terms, lam=1.0) == pytest.approx(0.0, abs=1e-9)
    assert L.level_set_residual(*terms, lam=0.0) > 1e-3
    assert L.level_set_residual(*terms, lam=-1.0) > 1e-3


def test_level_set_residual_with_a_rate_vanishes_for_a_sphere_that_grows_where_v_is_zero():
    """The ramp's form (``flow_level_ramp``): a path's level may change at a given rate. A
    sphere growing at speed a under V = 0 changes every point's level at −a."""
    a = 0.25
    terms = _sphere_sdf_terms(lambda t: torch.zeros(3) * t, lambda t: 0.3 + a * t,
                              lambda x: torch.zeros(len(x), 3),
                              lambda x: torch.zeros(len(x), 3, 3), 0.5)
    assert L.level_set_residual(*terms, lam=1.0) == pytest.approx(a * a, rel=1e-5)
    assert L.level_set_residual(*terms, lam=1.0, rate=torch.full((N,), -a)) == \
        pytest.approx(0.0, abs=1e-10)


def test_normal_strain_rate_sign():
    n = torch.tensor([[0.0, 0.0, 2.0]])  # normalised per row inside
    jac = torch.diag(torch.tensor([0.0, 0.0, 0.5])).unsqueeze(0)
    assert L.normal_strain_rate(jac, n).item() == pytest.approx(-0.5)


def test_smoothness_of_a_linear_field_is_its_kinetic_energy():
    v = torch.randn(N, 3)
    lap = torch.zeros(N, 3)
    assert L.smoothness_loss(v, lap, alpha=0.1) == pytest.approx(float((v ** 2).sum(1).mean()))
    lap = torch.ones(N, 3)
    expected = float(((v - 0.1) ** 2).sum(1).mean())
    assert L.smoothness_loss(v, lap, alpha=0.1) == pytest.approx(expected, rel=1e-6)


def test_sdf_fitting_terms():
    g = torch.tensor([[0.0, 0.0, 2.0], [3.0, 0.0, 0.0]])
    assert L.eikonal_loss(g) == pytest.approx((1 + 4) / 2)
    assert L.normal_loss(g, torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])) == \
        pytest.approx((0 + 2) / 2)
    phi = torch.tensor([0.0, 0.5, -0.5])
    assert L.surface_loss(phi) == pytest.approx(1 / 3)
    assert L.surface_area_loss(phi, 10.0) == pytest.approx((1 + 2 * math.exp(-5)) / 3)


def test_matching_is_weighted_squared_distance():
    a = torch.zeros(2, 3)
    b = torch.tensor([[1.0, 0, 0], [0, 2.0, 0]])
    assert L.matching_loss(a, b) == pytest.approx(2.5)
    assert L.matching_loss(a, b, torch.tensor([1.0, 0.0])) == pytest.approx(1.0)


def test_truncated_distance_fit():
    phi = torch.tensor([0.05, -0.05, 0.5, -0.3])
    d = torch.tensor([0.05, 0.05, 2.0, 0.0])
    # Far away only |φ| ≥ τ is asked; a spurious zero (last) is penalised.
    assert L.distance_loss(phi, d, truncation=0.1) == pytest.approx((0 + 0 + 0 + 0.01) / 4)


def test_continuity_is_the_squared_velocity_jump():
    v = torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    assert float(L.continuity_loss(v, v)) == 0.0
    jump = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    assert float(L.continuity_loss(v + jump, v)) == pytest.approx((1.0 + 9.0) / 2)


def test_acceleration_vanishes_on_steady_straight_paths_and_is_centripetal_on_a_circle():
    # A translation at constant speed: the velocity of every carried point never changes.
    steady = [torch.tensor([[0.3, -0.1, 0.2]]).expand(N, 3)] * 5
    assert float(L.acceleration_loss(steady, 0.25)) == 0.0
    # Uniform motion on a circle of radius r at angular speed w: |a| = r w², so the finite
    # difference of the velocity over a small step gives (r w²)².
    r, w, h = 0.5, 2.0, 1e-3
    theta = torch.rand(N) * 2 * math.pi
    angles = [theta + w * h * j for j in range(4)]
    vel = [torch.stack([-r * w * torch.sin(a), r * w * torch.cos(a), torch.zeros(N)], -1)
           for a in angles]
    assert float(L.acceleration_loss(vel, h)) == pytest.approx((r * w * w) ** 2, rel=1e-3)
    # The same circle through uneven steps (jittered time levels), each divided by its own.
    steps = [h, 2 * h, 0.5 * h]
    times = [0.0, h, 3 * h, 3.5 * h]
    vel = [torch.stack([-r * w * torch.sin(theta + w * t), r * w * torch.cos(theta + w * t),
                        torch.zeros(N)], -1) for t in times]
    assert float(L.acceleration_loss(vel, steps)) == pytest.approx((r * w * w) ** 2, rel=1e-3)
