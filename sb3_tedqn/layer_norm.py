"""
LayerNorm in the Q-network's hidden layers (Ba et al. 2016), placed as PQN places it (Gallici et al. 2025,
"Simplifying Deep Temporal Difference Learning"): Linear -> LayerNorm -> activation for every hidden layer,
none after the output layer.
"""

from torch import nn


def with_layer_norm(layers: nn.Sequential) -> nn.Sequential:
    """
    ``layers`` (an SB3 ``create_mlp`` head: linear layers and parameter-free modules) with an ``nn.LayerNorm`` over
    the outputs of every linear layer but the last, right after it. The linear modules are the same objects, so
    their initial weights (and the random draws that made them) are those of the network without LayerNorm.
    """
    linear = [i for i, layer in enumerate(layers) if isinstance(layer, nn.Linear)]
    hidden = set(linear[:-1])
    out: list[nn.Module] = []
    for i, layer in enumerate(layers):
        out.append(layer)
        if i in hidden:
            out.append(nn.LayerNorm(layer.out_features))
    return nn.Sequential(*out)
