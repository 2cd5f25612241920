"""The concentration card game (the paper's experiment 2), as a gymnasium environment.

n cards, n/2 pairs, lie shuffled face down in a row. The agent cannot see the row: it holds a
pointer that it moves one card left or right, and it can flip the card under the pointer.
Flipping two cards in a row is one attempt: if they match they stay face up for the rest of
the game and the agent earns 2/n (so clearing the table earns 1 in total); if not, the agent
sees both for one step and they turn back down. The game ends on the last match, or at the
time limit (50, 75 and 100 steps for n = 8, 10, 12 in the paper).

The observation, all one-hot vectors concatenated (their positions are in :data:`OBS_LAYOUT`):

- ``pointer_index`` (n): where the pointer is;
- ``pointer_value`` (n/2): the value of the card under the pointer if it is face up, else 0s;
- ``flipped_index`` (n), ``flipped_value`` (n/2): the face-up card that waits for its partner
  (the first card of the current attempt; on the step of a mismatch, the first card of that
  attempt, shown beside the second card under the pointer), else 0s;
- ``action`` (3): the previous action (0s at the start).

A value is seen only while its card is face up, so finding a pair means remembering where
each value was seen, possibly many steps ago and in no particular order: the non-sequential,
long-term recall the experiment tests. An agent with no memory can only guess.

Actions: 0 moves the pointer left, 1 right (it stops at the ends of the row), 2 flips the card
under it. Flipping a card that is already face up does nothing.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

__all__ = ["Concentration", "CONCENTRATION", "EPISODE_LENGTH", "obs_layout", "RandomPlayer", "RememberingPlayer",
           "SweepingPlayer", "LEFT", "RIGHT", "FLIP"]

CONCENTRATION = "gcmlite/Concentration-v0"

#: The paper's episode length for each number of cards.
EPISODE_LENGTH = {8: 50, 10: 75, 12: 100}

LEFT, RIGHT, FLIP = 0, 1, 2


def obs_layout(num_cards: int) -> dict[str, slice]:
    """Where each part of the observation sits, for ``num_cards`` cards."""
    sizes = {"pointer_index": num_cards, "pointer_value": num_cards // 2, "flipped_index": num_cards,
             "flipped_value": num_cards // 2, "action": 3}
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


class Concentration(gymnasium.Env):
    """The concentration game with ``num_cards`` cards (even, at least 4)."""

    metadata = {"render_modes": ["ansi"]}

    def __init__(self, num_cards: int = 8, max_steps: int | None = None, render_mode: str | None = None):
        if not isinstance(num_cards, (int, np.integer)) or num_cards < 4 or num_cards % 2:
            raise ValueError(f"num_cards must be an even integer >= 4; got {num_cards!r}")
        if render_mode not in (None, "ansi"):
            raise ValueError(f"unknown render_mode {render_mode!r}; choose None or 'ansi'")
        self.num_cards = int(num_cards)
        self.max_steps = EPISODE_LENGTH.get(self.num_cards, 10 * self.num_cards) if max_steps is None else max_steps
        self.render_mode = render_mode
        self.layout = obs_layout(self.num_cards)
        size = self.layout["action"].stop
        self.observation_space = spaces.Box(0.0, 1.0, (size,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.values = np.zeros(self.num_cards, dtype=np.int64)

    # -- the rules -------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.values = self.np_random.permutation(np.repeat(np.arange(self.num_cards // 2), 2))  # (n,)
        self.matched = np.zeros(self.num_cards, dtype=bool)
        self.pointer = int(self.np_random.integers(self.num_cards))
        self.waiting: int | None = None  # the first card of the current attempt
        self.shown: tuple[int, int] | None = None  # a mismatched pair, face up for one step
        self.last_action: int | None = None
        self.steps = 0
        return self._observation(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r}; choose 0 (left), 1 (right) or 2 (flip)")
        action = int(action)
        self.shown = None  # a mismatched pair turns back down as the agent acts again
        reward = 0.0
        if action == LEFT:
            self.pointer = max(self.pointer - 1, 0)
        elif action == RIGHT:
            self.pointer = min(self.pointer + 1, self.num_cards - 1)
        elif not self._face_up(self.pointer):
            if self.waiting is None:
                self.waiting = self.pointer
            elif self.values[self.waiting] == self.values[self.pointer]:
                self.matched[[self.waiting, self.pointer]] = True
                self.waiting = None
                reward = 2.0 / self.num_cards
            else:
                self.shown = (self.waiting, self.pointer)
                self.waiting = None
        self.last_action = action
        self.steps += 1
        terminated = bool(self.matched.all())
        truncated = not terminated and self.steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, {"matched": int(self.matched.sum()) // 2}

    def _face_up(self, card: int) -> bool:
        return bool(self.matched[card]) or card == self.waiting or (self.shown is not None and card in self.shown)

    # -- what the agent sees ---------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        L = self.layout
        obs[L["pointer_index"].start + self.pointer] = 1.0
        if self._face_up(self.pointer):
            obs[L["pointer_value"].start + self.values[self.pointer]] = 1.0
        first = self.waiting if self.shown is None else self.shown[0]
        if first is not None:
            obs[L["flipped_index"].start + first] = 1.0
            obs[L["flipped_value"].start + self.values[first]] = 1.0
        if self.last_action is not None:
            obs[L["action"].start + self.last_action] = 1.0
        return obs

    def render(self):
        """The row as text: face-down cards as '?', the pointer in brackets."""
        if self.render_mode != "ansi":
            return None
        cards = [str(v) if self._face_up(i) else "?" for i, v in enumerate(self.values)]
        return " ".join(f"[{c}]" if i == self.pointer else f" {c} " for i, c in enumerate(cards))


if CONCENTRATION not in gymnasium.registry:
    # The time limit is the environment's own (it depends on num_cards), not a wrapper's.
    gymnasium.register(id=CONCENTRATION, entry_point=Concentration)


class RandomPlayer:
    """Uniformly random actions, whatever it sees: what play without any thought earns.
    ``act(obs)`` returns the next action."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> int:
        return int(self.rng.integers(3))


class RememberingPlayer:
    """A scripted player with perfect memory, for a sense of scale: what remembering buys.

    It sees only the observations, remembers every value it has seen and where, and plays
    greedily: with a card waiting, it goes to that card's partner if it has seen it, else to
    the nearest card it has never seen; with no card waiting, it goes to a known pair if there
    is one, else to the nearest unseen card. ``act(obs)`` returns the next action.
    """

    def __init__(self, num_cards: int):
        self.n, self.layout = num_cards, obs_layout(num_cards)
        self.seen: dict[int, int] = {}  # card index -> value
        self.matched: set[int] = set()

    def act(self, obs: np.ndarray) -> int:
        L = self.layout
        pointer = int(obs[L["pointer_index"]].argmax())
        if obs[L["pointer_value"]].any():
            self.seen[pointer] = int(obs[L["pointer_value"]].argmax())
        waiting = int(obs[L["flipped_index"]].argmax()) if obs[L["flipped_value"]].any() else None
        if waiting is not None:
            self.seen[waiting] = int(obs[L["flipped_value"]].argmax())
        if obs[L["pointer_value"]].any() and waiting is None:  # face up, waiting for nothing: matched
            self.matched |= {i for i, v in self.seen.items() if v == self.seen[pointer]}
        open_cards = [i for i in range(self.n) if i not in self.matched]
        if waiting is not None:
            partner = [i for i in open_cards if i != waiting and self.seen.get(i) == self.seen[waiting]]
            targets = partner or [i for i in open_cards if i not in self.seen] or [i for i in open_cards if i != waiting]
        else:
            pairs = [i for i in open_cards if i in self.seen and
                     sum(self.seen.get(j) == self.seen[i] for j in open_cards if j != i) == 1]
            targets = pairs or [i for i in open_cards if i not in self.seen] or open_cards
        target = min(targets, key=lambda i: abs(i - pointer))
        if target == pointer:
            return FLIP
        return LEFT if target < pointer else RIGHT


class SweepingPlayer:
    """A player with no memory: the best we could write that acts on the current observation
    alone. It flips the card under the pointer whenever that card is face down, and otherwise
    walks: away from the first card of the attempt it sees (a mismatch shows that card beside
    the second, so it does not try the same two again), on in the direction of its last move,
    or, after a flip, left or right at random; it turns at the ends of the row.
    ``act(obs)`` returns the next action."""

    def __init__(self, num_cards: int, seed: int = 0):
        self.n, self.layout = num_cards, obs_layout(num_cards)
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> int:
        L = self.layout
        pointer = int(obs[L["pointer_index"]].argmax())
        if not obs[L["pointer_value"]].any():
            return FLIP
        first = int(obs[L["flipped_index"]].argmax()) if obs[L["flipped_index"]].any() else None
        last = int(obs[L["action"]].argmax()) if obs[L["action"]].any() else FLIP
        if first is not None and first != pointer:
            direction = RIGHT if first < pointer else LEFT
        elif last in (LEFT, RIGHT):
            direction = last
        else:
            direction = int(self.rng.integers(2))
        if pointer == 0:
            return RIGHT
        if pointer == self.n - 1:
            return LEFT
        return direction
