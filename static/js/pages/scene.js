// #/scenes/ID: a scene's views (click one to make it a goal), its goals, a top-down map, a
// form to register a goal from an image, and for a scene built from a capture, how it was built
// (the capture job's report); the server's drawn map of every scene.

import { getJSON, postJSON, postFile, viewPath, lazyImages, request } from '../api.js';
import { h, s, clear, fmtBytes, fmtNumber, fmtPose, timeElement, errorBox, facts, toast } from '../dom.js';

const HEADINGS = [0, 90, 180, 270];

/** The top-down map: a square per grid cell (`gridSize` metres), goals as arrows pointing their heading. */
function sceneMap(poses, goals, complete, gridSize) {
  const cells = new Map();
  for (const pose of poses) cells.set(`${pose.x},${pose.z}`, pose);
  const xs = [...cells.values()].map((p) => p.x);
  const zs = [...cells.values()].map((p) => p.z);
  const distinct = (values) => [...new Set(values)].sort((a, b) => a - b);
  // The scene's grid when the server gives it; else the smallest step between positions.
  let cell = Number(gridSize) > 0 ? Number(gridSize) : 0.5;
  if (!(Number(gridSize) > 0)) {
    for (const values of [distinct(xs), distinct(zs)]) {
      for (let i = 1; i < values.length; i += 1) cell = Math.min(cell, values[i] - values[i - 1] || cell);
    }
  }
  const minX = Math.min(...xs);
  const maxX = Math.max(...xs);
  const minZ = Math.min(...zs);
  const maxZ = Math.max(...zs);
  const columns = Math.round((maxX - minX) / cell) + 1;
  const rows = Math.round((maxZ - minZ) / cell) + 1;
  const size = Math.max(6, Math.min(28, Math.floor(300 / Math.max(columns, rows))));
  const pad = 4;
  const width = columns * size + pad * 2;
  const height = rows * size + pad * 2;
  // z grows up the map, x to the right.
  const cx = (x) => pad + ((x - minX) / cell) * size + size / 2;
  const cy = (z) => pad + ((maxZ - z) / cell) * size + size / 2;
  const svg = s('svg', {
    viewBox: `0 0 ${width} ${height}`,
    width,
    height,
    class: 'scene-map',
    role: 'img',
    'aria-label': complete
      ? `Top-down map: ${cells.size} grid cells, ${goals.length} goals`
      : `Top-down map of the ${goals.length} goals`,
  });
  for (const pose of cells.values()) {
    svg.append(s('rect', { class: 'cell', x: cx(pose.x) - size / 2, y: cy(pose.z) - size / 2, width: size - 1, height: size - 1 }));
  }
  const arrow = (pose, cls, label) => {
    const r = size * 0.38;
    const a = (pose.heading * Math.PI) / 180;
    const x = cx(pose.x);
    const y = cy(pose.z);
    const tip = [x + Math.sin(a) * r, y - Math.cos(a) * r];
    const left = [x + Math.sin(a + 2.5) * r * 0.8, y - Math.cos(a + 2.5) * r * 0.8];
    const right = [x + Math.sin(a - 2.5) * r * 0.8, y - Math.cos(a - 2.5) * r * 0.8];
    return s('polygon', { class: cls, points: [tip, left, right].map((p) => p.map((v) => v.toFixed(1)).join(',')).join(' ') }, label ? s('title', {}, label) : null);
  };
  for (const goal of goals) svg.append(arrow(goal.pose, 'goal-arrow', `Goal: state ${goal.state} (${fmtPose(goal.pose)})`));
  const marker = s('g', { class: 'map-marker' });
  svg.append(marker);
  return {
    el: svg,
    show(pose) {
      clear(marker);
      if (pose) marker.append(arrow(pose, 'current-arrow'));
    },
  };
}

/** The camera the views were taken with, in words. */
function cameraText(camera) {
  if (!camera) return undefined;
  const parts = [`${fmtNumber(camera.fov_degrees)}° wide`];
  if (camera.height_m !== null && camera.height_m !== undefined) parts.push(`${fmtNumber(camera.height_m)} m high`);
  parts.push(`tilted ${fmtNumber(camera.tilt_degrees)}° down`);
  return parts.join(', ');
}

// The report's figures, in the order they read best; anything else it holds follows.
const REPORT_LABELS = [
  ['layout', 'Capture layout'],
  ['frames_read', 'Frames read'],
  ['frames_used', 'Frames used'],
  ['composed_views', 'Views composed from a turn'],
  ['composed_from', 'Frames in composed views'],
  ['other_views', 'Views beside each state’s best'],
  ['states_with_one_view', 'States with one view'],
  ['frames_unused', 'Frames unused'],
  ['unused', 'Frames unused'],
  ['cells', 'Cells'],
  ['states', 'States'],
  ['dropped_cells', 'Dropped cells'],
  ['pose_error', 'Pose error'],
  ['pose_errors', 'Pose errors'],
  ['edges_walked', 'Edges walked'],
  ['edges_inferred', 'Edges inferred'],
  ['unreachable_pairs', 'Unreachable pairs'],
  ['notes', 'Notes'],
];

const labelOf = (key) => REPORT_LABELS.find(([k]) => k === key)?.[1] || key.replace(/_/g, ' ').replace(/^./, (c) => c.toUpperCase());

/** One value of the report: numbers and text as they are; lists as a count with the items; objects as key: value lines. */
function reportValue(value) {
  if (value === null || value === undefined) return '—';
  if (typeof value === 'number') return fmtNumber(value);
  if (typeof value !== 'object') return String(value);
  const line = (item) => (item && typeof item === 'object' ? Object.entries(item).map(([k, v]) => `${k}: ${typeof v === 'number' ? fmtNumber(v) : typeof v === 'object' ? JSON.stringify(v) : v}`).join(', ') : reportValue(item));
  if (Array.isArray(value)) {
    if (!value.length) return '0';
    return h('details', {}, h('summary', {}, fmtNumber(value.length)), h('ul', { class: 'report-list' }, value.map((item) => h('li', {}, line(item)))));
  }
  const entries = Object.entries(value);
  if (!entries.length) return '—';
  return h('ul', { class: 'report-list' }, entries.map(([k, v]) => h('li', {}, `${k.replace(/_/g, ' ')}: `, typeof v === 'object' && v !== null ? line(v) : reportValue(v))));
}

/** How a captured scene was built: the report's figures. */
function capturePanel(scene) {
  const report = scene.capture;
  if (!report || typeof report !== 'object') return null;
  const keys = [...REPORT_LABELS.map(([k]) => k).filter((k) => k in report), ...Object.keys(report).filter((k) => !REPORT_LABELS.some(([known]) => known === k))];
  return h(
    'section',
    { class: 'panel', 'aria-labelledby': 'capture-heading', id: 'capture-report' },
    h('h2', { id: 'capture-heading' }, 'Built from a capture'),
    facts(keys.map((key) => [labelOf(key), reportValue(report[key])])),
  );
}

/** The server's drawn map of any scene (`/scenes/{id}/map.png`): its legend and metres are in the image. */
function serverMapPanel(scene, images) {
  const map = h('img', {
    alt: `Map of ${scene.name} from above: cells, moves, cells no path joins to the rest${scene.capture ? ', dropped cells and where the frames were taken' : ''}; the legend is in the image`,
    class: 'capture-map',
    id: 'capture-map',
  });
  images.observe(map, `/scenes/${encodeURIComponent(scene.id)}/map.png`);
  return h(
    'section',
    { class: 'panel', 'aria-labelledby': 'server-map-heading', id: 'server-map' },
    h('h2', { id: 'server-map-heading' }, 'Map from above'),
    h('figure', {}, map, h('figcaption', { class: 'help' }, 'North (+z, heading 0) is up; the axes are in metres.')),
  );
}

export async function render(root, ctx) {
  const [id] = ctx.params;
  const sceneId = encodeURIComponent(id);
  const [scene, goalList] = await Promise.all([
    getJSON(`/scenes/${sceneId}`, { signal: ctx.signal }),
    getJSON(`/scenes/${sceneId}/goals`, { signal: ctx.signal }),
  ]);
  ctx.setTitle(scene.name);
  let goals = goalList.goals;
  const images = lazyImages(ctx.signal);
  // Every state's pose when the API gives them (`poses`, indexed by state); else the goals'.
  const allPoses = Array.isArray(scene.poses) && scene.poses.length === scene.states ? scene.poses : null;
  const poseOf = (state) => (allPoses ? allPoses[state] : goals.find((g) => g.state === state)?.pose);

  // Goals.
  const goalsBox = h('div');
  function paintGoals() {
    clear(goalsBox);
    if (!goals.length) {
      goalsBox.append(h('p', { class: 'muted' }, 'No goals yet: click a view below to make it one, or upload an image of the place.'));
      return;
    }
    goalsBox.append(
      h(
        'ul',
        { class: 'goal-cards' },
        goals.map((goal) => {
          const img = h('img', { alt: `View of goal state ${goal.state}`, width: scene.view_width, height: scene.view_height, class: 'thumb' });
          images.observe(img, viewPath(scene.id, goal.state));
          return h(
            'li',
            { class: 'goal-card', dataset: { state: goal.state } },
            img,
            h('strong', {}, `State ${goal.state}`),
            h('span', { class: 'muted' }, fmtPose(goal.pose)),
            h('span', { class: 'muted' }, goal.source === 'image' ? `from an image (distance ${fmtNumber(goal.match_distance)})` : 'chosen by state'),
          );
        }),
      ),
    );
  }

  // The goal-from-image form.
  const imageInput = h('input', { type: 'file', id: 'goal-image', name: 'image', accept: 'image/png,image/jpeg', 'aria-describedby': 'goal-image-help' });
  const imageMessage = h('div', { class: 'form-message', 'aria-live': 'polite' });
  const imageSubmit = h('button', { type: 'submit', class: 'button' }, 'Find its state');
  const imageForm = h(
    'form',
    { class: 'goal-image-form', id: 'goal-image-form' },
    h('div', { class: 'field' }, h('label', { for: 'goal-image' }, 'Goal image'), imageInput,
      h('p', { id: 'goal-image-help', class: 'help' }, 'A PNG or JPEG of the place; it is matched to the nearest view, never guessed.')),
    h('div', { class: 'form-actions' }, imageSubmit),
    imageMessage,
  );
  imageForm.addEventListener('submit', async (event) => {
    event.preventDefault();
    clear(imageMessage);
    const file = imageInput.files[0];
    if (!file) {
      imageMessage.append(errorBox('Choose an image first.'));
      imageInput.focus();
      return;
    }
    imageSubmit.disabled = true;
    try {
      const goal = await postFile(`/scenes/${scene.id}/goals`, 'image', file, { signal: ctx.signal });
      addGoal(goal);
      imageMessage.append(h('p', { class: 'ok' }, `Matched state ${goal.state} (mean difference ${fmtNumber(goal.match_distance)} of 255).`));
      imageForm.reset();
    } catch (error) {
      if (!ctx.signal.aborted) imageMessage.append(errorBox(error, 'No goal registered'));
    } finally {
      imageSubmit.disabled = false;
    }
  });

  // Views.
  const buttons = new Map();
  const headingFilter = h(
    'select',
    { id: 'heading-filter' },
    h('option', { value: 'all' }, 'Every heading'),
    HEADINGS.map((heading) => h('option', { value: String(heading) }, `Facing ${heading}°`)),
  );
  const viewGrid = h('ul', { class: 'view-grid', id: 'views' });
  function labelFor(state) {
    const isGoal = goals.some((g) => g.state === state);
    const pose = poseOf(state);
    return `State ${state}${pose ? `, ${fmtPose(pose)}` : ''}${isGoal ? ': a goal' : ': make it a goal'}`;
  }
  for (let state = 0; state < scene.states; state += 1) {
    const img = h('img', { alt: '', width: scene.view_width, height: scene.view_height, class: 'thumb', dataset: { state } });
    images.observe(img, viewPath(scene.id, state));
    const pose = poseOf(state);
    const poseText = h('span', { class: 'pose' }, pose ? fmtPose(pose) : '');
    const badge = h('span', { class: 'goal-badge', hidden: true }, 'goal');
    const button = h(
      'button',
      { type: 'button', class: 'view', dataset: { state } },
      img,
      h('span', { class: 'caption' }, h('span', { class: 'state-number' }, `#${state}`), badge),
      poseText,
    );
    button.setAttribute('aria-label', labelFor(state));
    button.addEventListener('click', () => makeGoal(state, button));
    button.addEventListener('mouseenter', () => map?.show(poseOf(state)));
    button.addEventListener('focus', () => map?.show(poseOf(state)));
    buttons.set(state, { button, badge, poseText, pose });
    viewGrid.append(h('li', { dataset: { heading: pose ? pose.heading : '' } }, button));
  }
  headingFilter.disabled = !allPoses;
  headingFilter.addEventListener('change', () => {
    for (const li of viewGrid.children) li.hidden = headingFilter.value !== 'all' && li.dataset.heading !== headingFilter.value;
  });

  function markGoals() {
    for (const [state, entry] of buttons) {
      const isGoal = goals.some((g) => g.state === state);
      entry.button.classList.toggle('is-goal', isGoal);
      entry.badge.hidden = !isGoal;
      const pose = poseOf(state);
      entry.poseText.textContent = pose ? fmtPose(pose) : '';
      entry.button.setAttribute('aria-label', labelFor(state));
    }
  }

  function addGoal(goal) {
    if (!goals.some((g) => g.id === goal.id)) goals = [...goals, goal];
    paintGoals();
    markGoals();
    paintMap();
  }

  async function makeGoal(state, button) {
    if (goals.some((g) => g.state === state)) {
      toast(`State ${state} is already a goal.`);
      return;
    }
    button.disabled = true;
    try {
      const goal = await postJSON(`/scenes/${scene.id}/goals`, { state }, { signal: ctx.signal });
      addGoal(goal);
      toast(`State ${state} is now a goal.`);
    } catch (error) {
      if (!ctx.signal.aborted) toast(error.detail || error.message, 'error');
    } finally {
      button.disabled = false;
      button.focus();
    }
  }

  // The map.
  const mapBox = h('div', { class: 'map-box' });
  let map = null;
  function paintMap() {
    clear(mapBox);
    const poses = allPoses || goals.map((g) => g.pose);
    if (!poses.length) {
      map = null;
      mapBox.append(h('p', { class: 'muted' }, 'The map shows the goals once there are some.'));
      return;
    }
    map = sceneMap(poses, goals, Boolean(allPoses), scene.grid_size);
    mapBox.append(map.el);
    if (!allPoses) mapBox.append(h('p', { class: 'help' }, 'This server lists the positions of goals only, so the map shows the goals, not the whole grid.'));
  }

  async function deleteScene(button) {
    if (button.dataset.confirm !== 'yes') {
      button.dataset.confirm = 'yes';
      button.textContent = 'Really delete? Click again';
      setTimeout(() => {
        button.dataset.confirm = '';
        button.textContent = 'Delete scene';
      }, 5000);
      return;
    }
    button.disabled = true;
    try {
      await request(`/scenes/${scene.id}`, { method: 'DELETE' });
      toast(`Deleted the scene ${scene.name}.`);
      location.hash = '#/scenes';
    } catch (error) {
      toast(error.detail || error.message, 'error');
      button.disabled = false;
    }
  }

  clear(root).append(
    h(
      'div',
      { class: 'page-head' },
      h('div', {}, h('h1', {}, scene.name), h('p', { class: 'breadcrumbs' }, h('a', { href: '#/scenes' }, '← All scenes'))),
      h(
        'div',
        { class: 'toolbar' },
        h('a', { class: 'button primary', href: `#/new?scene=${scene.id}` }, 'Start work on this scene'),
        h('button', { type: 'button', class: 'button danger', onclick: (event) => deleteScene(event.currentTarget) }, 'Delete scene'),
      ),
    ),
    h(
      'div',
      { class: 'scene-top' },
      h(
        'section',
        { class: 'panel', 'aria-labelledby': 'about-heading' },
        h('h2', { id: 'about-heading' }, 'About'),
        facts([
          ['States', fmtNumber(scene.states)],
          ['Views', scene.total_views > scene.states ? `${fmtNumber(scene.total_views)} (${fmtNumber(scene.total_views / scene.states)} a state; training draws one at each visit)` : `${fmtNumber(scene.total_views ?? scene.states)} (one a state)`],
          ['View size', `${scene.view_width}×${scene.view_height}`],
          ['Grid', scene.grid_size ? `${fmtNumber(scene.grid_size)} m` : undefined],
          ['Camera', cameraText(scene.camera)],
          ['Unreachable pairs', fmtNumber(scene.unreachable_pairs)],
          ['Blocked moves', fmtNumber(scene.blocked_moves)],
          ['Uploaded as', scene.source_format],
          ['Stored size', fmtBytes(scene.file_bytes)],
          ['Added', timeElement(scene.created_at)],
        ]),
      ),
      h('section', { class: 'panel', 'aria-labelledby': 'map-heading' }, h('h2', { id: 'map-heading' }, 'Map'), mapBox),
    ),
    serverMapPanel(scene, images),
    // append() would write a missing panel as the text "null".
    ...[capturePanel(scene)].filter(Boolean),
    h('section', { class: 'panel', 'aria-labelledby': 'goals-heading' }, h('h2', { id: 'goals-heading' }, 'Goals'), goalsBox, imageForm),
    h(
      'section',
      { class: 'panel', 'aria-labelledby': 'views-heading' },
      h(
        'div',
        { class: 'section-head' },
        h('h2', { id: 'views-heading' }, `Views (${fmtNumber(scene.states)})`),
        h('div', { class: 'toolbar' }, h('label', { for: 'heading-filter', class: 'inline-label' }, 'Show'), headingFilter),
      ),
      h('p', { class: 'help' }, 'Each state’s first-person view. Click a view (or press Enter on it) to make that state a goal.'),
      viewGrid,
    ),
  );
  paintGoals();
  markGoals();
  paintMap();
}
