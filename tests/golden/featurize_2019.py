"""Standalone transcription of the 2019 overcooked_ai 62-dim ``featurize_state``.

Source (transcribed, not imported; the 2019 code is not on PyPI):
  repository  HumanCompatibleAI/overcooked_ai
  commit      01239844dd8b2ff0527cf1ff3a86d140da85a1bf   (pre-"New layouts" PR #33 of 2020-07-07:
              onion-only IDX_TO_OBJ, ``order_list`` states, auto-cooking dynamics)
  files       overcooked_ai_py/mdp/overcooked_mdp.py
                  OvercookedGridworld.featurize_state, get_deltas_to_closest_location,
                  get_pot_states, get_counter_objects_dict, get_adjacent_features,
                  _get_terrain_type_pos_dict, _move_if_direction, get_valid_player_positions*
              overcooked_ai_py/planning/planners.py
                  MotionPlanner (graph, goals, plan reconstruction, min_cost_to_feature)
              overcooked_ai_py/planning/search.py  (commit 34b10b00bb0dec8cdf0f9f0bad2be04babb987e6)
                  Graph.shortest_paths / _get_node_index_path / are_in_same_cc
              overcooked_ai_py/mdp/actions.py, overcooked_ai_py/utils.py (pos_distance)
  used by     HumanCompatibleAI/human_aware_rl (NeurIPS 2019), human/data_processing_utils.py
              (commit 0912aec964b1f5372e24f5d0f1d4c07d21c427bd): states built by
              json_state_to_python_state (cook_time capped at 20, order_list=None), planner
              MediumLevelPlanner.from_pickle_or_compute(mdp, NO_COUNTERS_PARAMS) -> mlp.mp is
              MotionPlanner(mdp, counter_goals=[]).

The original code is MIT licensed:
  overcooked_ai, Copyright (c) the overcooked_ai authors (HumanCompatibleAI).
  Permission is hereby granted, free of charge, to any person obtaining a copy of this software
  and associated documentation files (the "Software"), to deal in the Software without
  restriction, including without limitation the rights to use, copy, modify, merge, publish,
  distribute, sublicense, and/or sell copies of the Software, and to permit persons to whom the
  Software is furnished to do so, subject to the following conditions: The above copyright notice
  and this permission notice shall be included in all copies or substantial portions of the
  Software. THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR IMPLIED.

Only what featurize_state needs is kept. Behaviour (including the bugs) is kept exactly:
  * pot_state["onion"]["one_onion"] / ["two_onion"] are never filled (get_pot_states uses the keys
    "1_items" / "2_items"), so closest_one_onion_pot / closest_two_onion_pot are always (0, 0);
  * ``direction == player.orientation`` compares an int with a tuple, so the
    ``p{i}_facing_empty_counter`` key is never created (hence 29 features per player, not 30);
  * the "absolute position" appended to player 1's vector is player 0's position;
  * get_adjacent_features returns the player's own position instead of the adjacent one (dead code
    only, because of the facing-counter bug above).
Differences from the original that cannot change any output:
  * scipy's all-pairs shortest_path on the unit-cost graph is replaced by BFS (same distances);
  * plans are computed lazily and cached instead of precomputing all_plans;
  * state/player/object classes are reduced to the attributes featurize_state reads.

Input: the canonical state dict of tests/golden (see FEATURIZE_SPEC.md), via ``state_from_canonical``.
"""
from collections import defaultdict, deque

import numpy as np

# ---------------------------------------------------------------- actions.py
NORTH, SOUTH, EAST, WEST = (0, -1), (0, 1), (1, 0), (-1, 0)
ALL_DIRECTIONS = INDEX_TO_DIRECTION = [NORTH, SOUTH, EAST, WEST]
DIRECTION_TO_INDEX = {a: i for i, a in enumerate(INDEX_TO_DIRECTION)}
OPPOSITE_DIRECTIONS = {NORTH: SOUTH, SOUTH: NORTH, EAST: WEST, WEST: EAST}
STAY = (0, 0)
INTERACT = "interact"
ALL_ACTIONS = INDEX_TO_DIRECTION + [STAY, INTERACT]
MOTION_ACTIONS = ALL_DIRECTIONS + [STAY]


def move_in_direction(point, direction):
    assert direction in MOTION_ACTIONS
    x, y = point
    dx, dy = direction
    return (x + dx, y + dy)


def determine_action_for_change_in_pos(old_pos, new_pos):
    if old_pos == new_pos:
        return STAY
    direction = (new_pos[0] - old_pos[0], new_pos[1] - old_pos[1])
    assert direction in ALL_DIRECTIONS
    return direction


def pos_distance(pos0, pos1):  # utils.py
    return tuple(np.array(pos0) - np.array(pos1))


# ---------------------------------------------------------------- state classes (reduced)
class ObjectState:
    def __init__(self, name, position, state=None):
        self.name = name
        self.position = tuple(position)
        self.state = state  # soups: (soup_type, num_items, cook_time)


class PlayerState:
    def __init__(self, position, orientation, held_object=None):
        self.position = tuple(position)
        self.orientation = tuple(orientation)
        self.held_object = held_object

    @property
    def pos_and_or(self):
        return (self.position, self.orientation)


class OvercookedState:
    def __init__(self, players, objects):
        self.players = tuple(players)
        self.objects = objects  # dict pos -> ObjectState, insertion order matters (tie-breaks)

    def has_object(self, pos):
        return pos in self.objects

    def get_object(self, pos):
        return self.objects[pos]


def _obj_from_canonical(o, position):
    if o["name"] == "soup":
        if o.get("n_tomatoes", 0):
            raise ValueError("2019 featurization has no tomatoes")
        # 2019 soup state (soup_type, num_items, cook_time); cook_time 0 = not cooking,
        # capped at 20 like human_aware_rl json_obj_to_python_obj_state.
        cook = max(int(o["cooking_tick"]), 0)
        return ObjectState("soup", position, ("onion", int(o["n_onions"]), min(cook, 20)))
    return ObjectState(o["name"], position)


def state_from_canonical(cs):
    """Canonical golden state dict -> 2019 OvercookedState. Objects are inserted in the order of
    cs['objects'] (row-major by (y, x) in the golden file)."""
    players = []
    for p in cs["players"]:
        h = p["held_object"]
        held = None if h is None else _obj_from_canonical(h, p["position"])
        players.append(PlayerState(p["position"], p["orientation"], held))
    objects = {}
    for o in cs["objects"]:
        pos = tuple(o["position"])
        objects[pos] = _obj_from_canonical(o, pos)
    return OvercookedState(players, objects)


# ---------------------------------------------------------------- search.py Graph (BFS version)
class Graph:
    def __init__(self, successors, encoder, decoder):
        # successors[i]: sorted list of node indices j with adjacency[i][j] != 0 (CSR row order)
        self.successors = successors
        self._encoder = encoder
        self._decoder = decoder
        n = len(successors)
        # unit costs -> BFS gives the same matrix as scipy.sparse.csgraph.shortest_path
        self.distance_matrix = np.full((n, n), np.inf)
        for s in range(n):
            self.distance_matrix[s, s] = 0
            q = deque([s])
            while q:
                u = q.popleft()
                for v in successors[u]:
                    if self.distance_matrix[s, v] == np.inf:
                        self.distance_matrix[s, v] = self.distance_matrix[s, u] + 1
                        q.append(v)
        # weakly connected components (scipy connected_components default)
        undirected = defaultdict(set)
        for u, vs in enumerate(successors):
            for v in vs:
                undirected[u].add(v)
                undirected[v].add(u)
        self.cc_label = [-1] * n
        c = 0
        for s in range(n):
            if self.cc_label[s] >= 0:
                continue
            self.cc_label[s] = c
            q = deque([s])
            while q:
                u = q.popleft()
                for v in undirected[u]:
                    if self.cc_label[v] < 0:
                        self.cc_label[v] = c
                        q.append(v)
            c += 1

    def get_node_path(self, start_node, goal_node):
        start_index, goal_index = self._encoder[start_node], self._encoder[goal_node]
        return [self._decoder[i] for i in self._get_node_index_path(start_index, goal_index)]

    def _get_node_index_path(self, start_index, goal_index):
        if start_index == goal_index:
            return [goal_index]
        best_index, smallest_dist = None, np.inf
        for s in self.successors[start_index]:
            curr_dist = self.distance_matrix[s][goal_index]
            if curr_dist < smallest_dist:
                best_index, smallest_dist = s, curr_dist
        if best_index is None:
            raise RuntimeError("NotConnectedError")
        return [start_index] + self._get_node_index_path(best_index, goal_index)

    def are_in_same_cc(self, node1, node2):
        return self.cc_label[self._encoder[node1]] == self.cc_label[self._encoder[node2]]


# ---------------------------------------------------------------- overcooked_mdp.py (reduced)
class OvercookedGridworld2019:
    def __init__(self, grid_rows, cook_time=20, num_items_for_soup=3):
        """grid_rows: layout rows as strings; '1'/'2' (start cells) become ' ' (from_grid)."""
        self.terrain_mtx = [[" " if c in "12" else c for c in row] for row in grid_rows]
        self.height = len(self.terrain_mtx)
        self.width = len(self.terrain_mtx[0])
        self.soup_cooking_time = cook_time
        self.num_items_for_soup = num_items_for_soup
        self.terrain_pos_dict = self._get_terrain_type_pos_dict()

    def _get_terrain_type_pos_dict(self):
        pos_dict = defaultdict(list)
        for y, terrain_row in enumerate(self.terrain_mtx):
            for x, terrain_type in enumerate(terrain_row):
                pos_dict[terrain_type].append((x, y))
        return pos_dict

    def get_terrain_type_at_pos(self, pos):
        x, y = pos
        return self.terrain_mtx[y][x]

    def get_valid_player_positions(self):
        return self.terrain_pos_dict[" "]

    def get_valid_player_positions_and_orientations(self):
        valid_states = []
        for pos in self.get_valid_player_positions():
            valid_states.extend([(pos, d) for d in ALL_DIRECTIONS])
        return valid_states

    def _move_if_direction(self, position, orientation, action):
        if action == INTERACT:
            return position, orientation
        new_pos = move_in_direction(position, action)
        new_orientation = orientation if action == STAY else action
        if new_pos not in self.get_valid_player_positions():
            return position, new_orientation
        return new_pos, new_orientation

    def get_adjacent_features(self, player):
        adj_feats = []
        pos = player.position
        for d in ALL_DIRECTIONS:
            adj_pos = move_in_direction(pos, d)
            adj_feats.append((pos, self.get_terrain_type_at_pos(adj_pos)))  # sic: pos, not adj_pos
        return adj_feats

    def get_dish_dispenser_locations(self):
        return list(self.terrain_pos_dict["D"])

    def get_onion_dispenser_locations(self):
        return list(self.terrain_pos_dict["O"])

    def get_serving_locations(self):
        return list(self.terrain_pos_dict["S"])

    def get_pot_locations(self):
        return list(self.terrain_pos_dict["P"])

    def get_pot_states(self, state):
        pots_states_dict = {}
        pots_states_dict["empty"] = []
        pots_states_dict["onion"] = defaultdict(list)
        pots_states_dict["tomato"] = defaultdict(list)
        for pot_pos in self.get_pot_locations():
            if not state.has_object(pot_pos):
                pots_states_dict["empty"].append(pot_pos)
            else:
                soup_obj = state.get_object(pot_pos)
                soup_type, num_items, cook_time = soup_obj.state
                if 0 < num_items < self.num_items_for_soup:
                    pots_states_dict[soup_type]["{}_items".format(num_items)].append(pot_pos)
                elif num_items == self.num_items_for_soup:
                    assert cook_time <= self.soup_cooking_time
                    if cook_time == self.soup_cooking_time:
                        pots_states_dict[soup_type]["ready"].append(pot_pos)
                    else:
                        pots_states_dict[soup_type]["cooking"].append(pot_pos)
                else:
                    raise ValueError("Pot with more than {} items".format(self.num_items_for_soup))
                if 0 < num_items < self.num_items_for_soup:
                    pots_states_dict[soup_type]["partially_full"].append(pot_pos)
        return pots_states_dict

    def get_counter_objects_dict(self, state, counter_subset=None):
        counters_considered = self.terrain_pos_dict["X"] if counter_subset is None else counter_subset
        counter_objects_dict = defaultdict(list)
        for obj in state.objects.values():
            if obj.position in counters_considered:
                counter_objects_dict[obj.name].append(obj.position)
        return counter_objects_dict

    def featurize_state(self, overcooked_state, mp):
        """Encode state with some manually designed features. (2019 featurize_state; ``mp`` plays
        the role of ``mlp.mp``.)"""
        all_features = {}

        IDX_TO_OBJ = ["onion", "soup", "dish"]
        OBJ_TO_IDX = {o_name: idx for idx, o_name in enumerate(IDX_TO_OBJ)}

        counter_objects = self.get_counter_objects_dict(overcooked_state)
        pot_state = self.get_pot_states(overcooked_state)

        for i, player in enumerate(overcooked_state.players):
            orientation_idx = DIRECTION_TO_INDEX[player.orientation]
            all_features["p{}_orientation".format(i)] = np.eye(4)[orientation_idx]
            obj = player.held_object

            if obj is None:
                held_obj_name = "none"
                all_features["p{}_objs".format(i)] = np.zeros(len(IDX_TO_OBJ))
            else:
                held_obj_name = obj.name
                obj_idx = OBJ_TO_IDX[held_obj_name]
                all_features["p{}_objs".format(i)] = np.eye(len(IDX_TO_OBJ))[obj_idx]

            if held_obj_name == "onion":
                all_features["p{}_closest_onion".format(i)] = (0, 0)
            else:
                onion_locations = self.get_onion_dispenser_locations() + counter_objects["onion"]
                all_features["p{}_closest_onion".format(i)] = self.get_deltas_to_closest_location(player, onion_locations, mp)

            empty_pot_locations = pot_state["empty"]
            all_features["p{}_closest_empty_pot".format(i)] = self.get_deltas_to_closest_location(player, empty_pot_locations, mp)
            one_onion_pot_locations = pot_state["onion"]["one_onion"]  # BUG: key is never filled
            all_features["p{}_closest_one_onion_pot".format(i)] = self.get_deltas_to_closest_location(player, one_onion_pot_locations, mp)
            two_onion_pot_locations = pot_state["onion"]["two_onion"]  # BUG: key is never filled
            all_features["p{}_closest_two_onion_pot".format(i)] = self.get_deltas_to_closest_location(player, two_onion_pot_locations, mp)
            cooking_pot_locations = pot_state["onion"]["cooking"]
            all_features["p{}_closest_cooking_pot".format(i)] = self.get_deltas_to_closest_location(player, cooking_pot_locations, mp)
            ready_pot_locations = pot_state["onion"]["ready"]
            all_features["p{}_closest_ready_pot".format(i)] = self.get_deltas_to_closest_location(player, ready_pot_locations, mp)

            if held_obj_name == "dish":
                all_features["p{}_closest_dish".format(i)] = (0, 0)
            else:
                dish_locations = self.get_dish_dispenser_locations() + counter_objects["dish"]
                all_features["p{}_closest_dish".format(i)] = self.get_deltas_to_closest_location(player, dish_locations, mp)

            if held_obj_name == "soup":
                all_features["p{}_closest_soup".format(i)] = (0, 0)
            else:
                soup_locations = counter_objects["soup"]
                all_features["p{}_closest_soup".format(i)] = self.get_deltas_to_closest_location(player, soup_locations, mp)
            all_features["p{}_closest_serving".format(i)] = self.get_deltas_to_closest_location(player, self.get_serving_locations(), mp)

            for direction, pos_and_feat in enumerate(self.get_adjacent_features(player)):
                adj_pos, feat = pos_and_feat
                if direction == player.orientation:  # BUG: int vs tuple, never true
                    if feat == "X" and adj_pos not in overcooked_state.objects.keys():
                        all_features["p{}_facing_empty_counter".format(i)] = [1]
                    else:
                        all_features["p{}_facing_empty_counter".format(i)] = [0]
                all_features["p{}_wall_{}".format(i, direction)] = [0] if feat == " " else [1]

        features_np = {k: np.array(v) for k, v in all_features.items()}

        p0, p1 = overcooked_state.players
        p0_dict = {k: v for k, v in features_np.items() if k[:2] == "p0"}
        p1_dict = {k: v for k, v in features_np.items() if k[:2] == "p1"}
        p0_features = np.concatenate(list(p0_dict.values()))
        p1_features = np.concatenate(list(p1_dict.values()))

        p1_rel_to_p0 = np.array(pos_distance(p1.position, p0.position))
        abs_pos_p0 = np.array(p0.position)
        ordered_features_p0 = np.squeeze(np.concatenate([p0_features, p1_features, p1_rel_to_p0, abs_pos_p0]))

        p0_rel_to_p1 = np.array(pos_distance(p0.position, p1.position))
        abs_pos_p1 = np.array(p0.position)  # BUG: player 0's position
        ordered_features_p1 = np.squeeze(np.concatenate([p1_features, p0_features, p0_rel_to_p1, abs_pos_p1]))
        return ordered_features_p0, ordered_features_p1

    def get_deltas_to_closest_location(self, player, locations, mp):
        _, closest_loc = mp.min_cost_to_feature(player.pos_and_or, locations, with_argmin=True)
        if closest_loc is None:
            return (0, 0)
        dy_loc, dx_loc = pos_distance(closest_loc, player.position)  # sic: names swapped, value is (dx, dy)
        return dy_loc, dx_loc


# ---------------------------------------------------------------- planners.py MotionPlanner
class MotionPlanner2019:
    def __init__(self, mdp, counter_goals=()):
        self.mdp = mdp
        self.counter_goals = list(counter_goals)
        self.graph_problem = self._graph_from_grid()
        self.motion_goals_for_pos = self._get_goal_dict()
        self._plan_cache = {}

    def _graph_from_grid(self):
        state_decoder = dict(enumerate(self.mdp.get_valid_player_positions_and_orientations()))
        pos_encoder = {ms: i for i, ms in state_decoder.items()}
        successors = []
        for state_index in range(len(state_decoder)):
            start_motion_state = state_decoder[state_index]
            succ = set()
            for action, successor_motion_state in self._get_valid_successor_motion_states(start_motion_state):
                succ.add(pos_encoder[successor_motion_state])  # cost 1 for every action
            successors.append(sorted(succ))
        return Graph(successors, pos_encoder, state_decoder)

    def _get_valid_successor_motion_states(self, start_motion_state):
        start_position, start_orientation = start_motion_state
        return [(a, self.mdp._move_if_direction(start_position, start_orientation, a)) for a in ALL_ACTIONS]

    def get_plan(self, start_pos_and_or, goal_pos_and_or):
        key = (start_pos_and_or, goal_pos_and_or)
        if key not in self._plan_cache:
            assert self.is_valid_motion_start_goal_pair(start_pos_and_or, goal_pos_and_or)
            self._plan_cache[key] = self._compute_plan(start_pos_and_or, goal_pos_and_or)
        return self._plan_cache[key]

    def get_gridworld_distance(self, start_pos_and_or, goal_pos_and_or):
        assert self.is_valid_motion_start_goal_pair(start_pos_and_or, goal_pos_and_or)
        _, _, plan_cost = self.get_plan(start_pos_and_or, goal_pos_and_or)
        return plan_cost - 1  # removing interaction cost

    def is_valid_motion_start_goal_pair(self, start_pos_and_or, goal_pos_and_or, debug=False):
        if not self.is_valid_motion_goal(goal_pos_and_or):
            return False
        if not self.positions_are_connected(start_pos_and_or, goal_pos_and_or):
            return False
        return True

    def is_valid_motion_goal(self, goal_pos_and_or):
        goal_position, goal_orientation = goal_pos_and_or
        if goal_position not in self.mdp.get_valid_player_positions():
            return False
        pos_of_facing_terrain = move_in_direction(goal_position, goal_orientation)
        facing_terrain_type = self.mdp.get_terrain_type_at_pos(pos_of_facing_terrain)
        if facing_terrain_type == " " or (facing_terrain_type == "X" and pos_of_facing_terrain not in self.counter_goals):
            return False
        return True

    def _compute_plan(self, start_motion_state, goal_motion_state):
        positions_plan = self._get_position_plan_from_graph(start_motion_state, goal_motion_state)
        return self.action_plan_from_positions(positions_plan, start_motion_state, goal_motion_state)

    def positions_are_connected(self, start_pos_and_or, goal_pos_and_or):
        return self.graph_problem.are_in_same_cc(start_pos_and_or, goal_pos_and_or)

    def _get_position_plan_from_graph(self, start_node, end_node):
        node_path = self.graph_problem.get_node_path(start_node, end_node)
        assert node_path[0] == start_node and node_path[-1] == end_node
        return [state_node[0] for state_node in node_path[1:]]

    def action_plan_from_positions(self, position_list, start_motion_state, goal_motion_state):
        goal_position, goal_orientation = goal_motion_state
        action_plan, pos_and_or_path = [], []
        position_to_go = list(position_list)
        curr_pos, curr_or = start_motion_state
        while position_to_go and curr_pos != goal_position:
            next_pos = position_to_go.pop(0)
            action = determine_action_for_change_in_pos(curr_pos, next_pos)
            action_plan.append(action)
            curr_or = action if action != STAY else curr_or
            pos_and_or_path.append((next_pos, curr_or))
            curr_pos = next_pos
        if curr_or != goal_orientation:
            new_pos, _ = self.mdp._move_if_direction(curr_pos, curr_or, goal_orientation)
            assert new_pos == goal_position
            action_plan.append(goal_orientation)
            pos_and_or_path.append((goal_position, goal_orientation))
        action_plan.append(INTERACT)
        pos_and_or_path.append((goal_position, goal_orientation))
        return action_plan, pos_and_or_path, len(action_plan)

    def min_cost_to_feature(self, start_pos_and_or, feature_pos_list, with_argmin=False, debug=False):
        start_pos = start_pos_and_or[0]
        assert self.mdp.get_terrain_type_at_pos(start_pos) != "X"
        min_dist = np.inf
        best_feature = None
        for feature_pos in feature_pos_list:
            for feature_goal in self.motion_goals_for_pos[feature_pos]:
                if not self.is_valid_motion_start_goal_pair(start_pos_and_or, feature_goal, debug=debug):
                    continue
                curr_dist = self.get_gridworld_distance(start_pos_and_or, feature_goal)
                if curr_dist < min_dist:
                    best_feature = feature_pos
                    min_dist = curr_dist
        min_cost = min_dist + 1
        if with_argmin:
            return min_cost, best_feature
        return min_cost

    def _get_goal_dict(self):
        terrain_feature_locations = []
        for terrain_type, pos_list in self.mdp.terrain_pos_dict.items():
            if terrain_type != " ":
                terrain_feature_locations += pos_list
        return {fp: self._get_possible_motion_goals_for_feature(fp) for fp in terrain_feature_locations}

    def _get_possible_motion_goals_for_feature(self, goal_pos):
        goals = []
        valid_positions = self.mdp.get_valid_player_positions()
        for d in ALL_DIRECTIONS:
            adjacent_pos = move_in_direction(goal_pos, d)
            if adjacent_pos in valid_positions:
                goals.append((adjacent_pos, OPPOSITE_DIRECTIONS[d]))
        return goals


def _names_62():
    per = (["orientation_" + d for d in "NSEW"] + ["held_onion", "held_soup", "held_dish"])
    for f in ["onion", "empty_pot", "one_onion_pot", "two_onion_pot", "cooking_pot", "ready_pot",
              "dish", "soup", "serving"]:
        per += ["closest_%s_dx" % f, "closest_%s_dy" % f]
    per += ["wall_" + d for d in "NSEW"]
    assert len(per) == 29
    return (["self." + n for n in per] + ["other." + n for n in per]
            + ["other_minus_self_dx", "other_minus_self_dy", "p0_abs_x", "p0_abs_y"])  # sic: p0 for both players


FEATURE_NAMES_62 = _names_62()


def featurize_canonical(grid_rows, canonical_state, mp=None):
    """Convenience: 62-dim features (list of 2 int lists) of a canonical golden state."""
    mdp = OvercookedGridworld2019(grid_rows)
    if mp is None:
        mp = MotionPlanner2019(mdp, counter_goals=[])
    f0, f1 = mdp.featurize_state(state_from_canonical(canonical_state), mp)
    assert f0.shape == (62,) and f1.shape == (62,)
    return [[int(v) for v in f0], [int(v) for v in f1]]
