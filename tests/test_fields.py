"""Forward-mode derivatives of the fields against autograd."""

import torch
from torch.func import hessian, jacrev

from core.fields import implicit_field, velocity_field

torch.manual_seed(0)


def _inputs(n=7, latent=4):
    return torch.randn(n, 3 + 1 + 2 * latent, dtype=torch.float64) * 0.5


def test_velocity_jacobian_and_laplacian_match_autograd():
    net = velocity_field(4, 16, 3, out_scale=1.0, position_scale=3.0).double()
    x = _inputs()
    jet = net.jet(x, n_diff=3, second=True)
    for i in range(len(x)):
        f = lambda p: net(torch.cat([p, x[i, 3:]]).unsqueeze(0)).squeeze(0)  # noqa: E731
        jac = jacrev(f)(x[i, :3])
        hess = hessian(f)(x[i, :3])  # (3 out, 3, 3)
        torch.testing.assert_close(jet.value[i], f(x[i, :3]))
        torch.testing.assert_close(jet.grad[i], jac)
        torch.testing.assert_close(jet.second[i], torch.diagonal(hess, dim1=1, dim2=2))


def test_implicit_jet_matches_autograd_gradient_including_time():
    net = implicit_field(4, 16, 3, beta=100.0, init_radius=0.5).double()
    with torch.no_grad():  # give time and latent columns a non-zero weight
        net.linears[0].weight[:, 3:].normal_(0, 0.5)
    x = _inputs().requires_grad_(True)
    jet = net.jet(x, n_diff=4)
    (grad,) = torch.autograd.grad(net(x).sum(), x)
    torch.testing.assert_close(jet.grad[:, 0, :], grad[:, :4])


def test_written_out_gradient_matches_autograd_and_trains_like_double_backward():
    net = implicit_field(4, 16, 3, beta=20.0, init_radius=0.5).double()
    with torch.no_grad():
        net.linears[0].weight[:, 3:].normal_(0, 0.5)
    x = _inputs().requires_grad_(True)
    value, grad = net.value_and_input_grad(x)
    (reference,) = torch.autograd.grad(net(x).sum(), x, create_graph=True)
    torch.testing.assert_close(value, net(x).squeeze(-1))
    torch.testing.assert_close(grad, reference)

    # An eikonal-style loss on the gradient: its parameter gradients (a second derivative of
    # the net) are those that double backward through autograd.grad gives.
    def parameter_grads(g):
        loss = ((g[:, :3].norm(dim=-1) - 1.0) ** 2).mean() + g[:, 3].pow(2).mean()
        return torch.autograd.grad(loss, list(net.parameters()), retain_graph=True,
                                   allow_unused=True)

    ours, theirs = parameter_grads(grad), parameter_grads(reference)
    assert ours[-1] is None and theirs[-1] is None  # the last bias does not move the gradient
    for a, b in zip(ours[:-1], theirs[:-1]):
        torch.testing.assert_close(a, b)


def test_geometric_init_is_a_sphere_for_any_time_and_code():
    torch.manual_seed(3)
    net = implicit_field(4, 64, 4, beta=100.0, init_radius=0.5)
    d = torch.randn(200, 3)
    d = d / d.norm(dim=1, keepdim=True)

    def phi_at(radius, t=None, z=None):
        t = torch.rand(200, 1) if t is None else t
        z = torch.randn(200, 8) if z is None else z
        return net(torch.cat([radius * d, t, z], dim=1)).squeeze(-1)

    # φ grows along every ray and crosses zero between the centre and twice the radius.
    assert (phi_at(0.0) < 0).all() and (phi_at(1.0) > 0).all()
    assert (phi_at(1.0) > phi_at(0.5)).all() and (phi_at(0.5) > phi_at(0.0)).all()
    # The time and latent columns start at zero: every pair and time starts from one shape.
    t, z = torch.zeros(200, 1), torch.zeros(200, 8)
    torch.testing.assert_close(phi_at(0.5), phi_at(0.5, t, z))
