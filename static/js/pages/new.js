// #/new: queue a pretrain, train, baseline, finetune or evaluate job. The page checks little
// itself: the API validates everything up front, and its `detail` is shown next to the field
// it names (and in a summary above the button).

import { getJSON, postJSON } from '../api.js';
import { h, clear, shortId, fmtNumber, fmtTime, fmtDuration, errorBox } from '../dom.js';
import { scenesById, KIND_LABELS } from '../common.js';

const KINDS = {
  pretrain: 'Self-supervised pretraining of the encoder, forward/inverse models and reward head. Starts from scratch.',
  train: 'HAUSR: the actor-critic with successor features, optionally from a pretrain checkpoint.',
  baseline: 'The siamese A3C of Zhu et al., for comparison, optionally from a pretrain checkpoint.',
  finetune: 'Continue a trained checkpoint on new goals (transfer).',
  evaluate: 'Per-goal success, length and SPL of a trained checkpoint, beside a random policy.',
};

const TRAINING = ['train', 'baseline', 'finetune'];
const ALL = Object.keys(KINDS);

// [key, label, kinds, placeholder when the preset leaves the key unset, help]. Placeholders
// show the chosen preset's value for the chosen kind (GET /presets).
const FIELDS = [
  ['steps', (k) => (k === 'pretrain' ? 'Transitions to collect' : 'Environment steps'), ['pretrain', ...TRAINING], null, null],
  ['agents', () => 'Parallel agents', ['pretrain', ...TRAINING], null, 'Spread round-robin over the goals.'],
  ['resolution', () => 'Input resolution', ALL, null, 'Side of the square grayscale input (36–256).'],
  ['learning_rate', () => 'Learning rate', TRAINING, null, null],
  ['pretrain_learning_rate', () => 'Learning rate', ['pretrain'], null, null],
  ['batch_size', () => 'Batch size', ['pretrain'], null, null],
  ['pretrain_updates', () => 'Gradient steps', ['pretrain'], 'one pass', 'Blank: one pass over the transitions.'],
  ['episodes', () => 'Episodes per goal', ['evaluate'], null, null],
  ['max_steps', () => 'Episode step limit', ['evaluate', ...TRAINING], (k) => (k === 'evaluate' ? '500' : '5,000'), null],
  ['seed', () => 'Seed', ALL, null, null],
  ['threads', () => 'Cores', ALL, 'every core', 'Cores (learners) this job uses.'],
];
const ADVANCED = [
  ['report_every', () => 'Steps between reports', ['pretrain', ...TRAINING], null, 'How often the curves get a point.'],
  ['checkpoint_every', () => 'Steps between checkpoints', ['pretrain', ...TRAINING], null, null],
];

/** "about 18 min here", or why there is no figure. */
function timeText(seconds, measured) {
  if (seconds === null || seconds === undefined) return measured ? 'not measured on this server yet' : 'measuring this server’s speed…';
  return `about ${fmtDuration(seconds)} here`;
}

/** A typed value: a number when it reads as one, the text itself otherwise (the API says why). */
function parseValue(text) {
  const trimmed = text.trim();
  if (!trimmed) return undefined;
  const plain = trimmed.replace(/[,_\s]/g, '');
  const number = Number(plain);
  return plain !== '' && Number.isFinite(number) ? number : trimmed;
}

function checkpointLabel(c) {
  const method = c.method ? `/${c.method}` : '';
  return `${c.kind}${method} · ${fmtNumber(c.steps)} steps${c.finished ? '' : ' (unfinished)'} · ${shortId(c.id)} · ${fmtTime(c.created_at)}`;
}

function suits(kind, checkpoint) {
  if (kind === 'train' || kind === 'baseline') return checkpoint.kind === 'pretrain';
  if (kind === 'finetune' || kind === 'evaluate') return checkpoint.kind !== 'pretrain';
  return false;
}

export async function render(root, ctx) {
  ctx.setTitle('Start work');
  const scenes = await scenesById(ctx.signal, true);
  const { checkpoints } = await getJSON('/checkpoints?limit=1000', { signal: ctx.signal });
  const presets = await getJSON('/presets', { signal: ctx.signal });
  const presetByName = new Map(presets.presets.map((p) => [p.name, p]));
  const byId = new Map(checkpoints.map((c) => [c.id, c]));
  const wantedCheckpoint = byId.get(ctx.query.get('checkpoint') || '') || null;
  let kind = KINDS[ctx.query.get('kind')] ? ctx.query.get('kind') : wantedCheckpoint ? 'evaluate' : 'train';

  const fieldErrors = new Map();
  function fieldError(key) {
    if (!fieldErrors.has(key)) fieldErrors.set(key, h('p', { class: 'field-error', id: `error-${key}`, hidden: true }));
    return fieldErrors.get(key);
  }

  // Kind.
  const kindRadios = ALL.map((k) =>
    h(
      'label',
      { class: 'radio-card' },
      h('input', { type: 'radio', name: 'kind', value: k, checked: k === kind }),
      h('span', {}, h('strong', {}, KIND_LABELS[k]), h('span', { class: 'help' }, KINDS[k])),
    ),
  );
  const kindSet = h('fieldset', { class: 'kind-set', id: 'field-kind' }, h('legend', {}, 'What to do'), h('div', { class: 'radio-grid' }, kindRadios), fieldError('kind'));

  // Scene and checkpoint.
  const sceneSelect = h('select', { id: 'field-scene', name: 'scene', 'aria-describedby': 'error-scene' });
  const checkpointSelect = h('select', { id: 'field-checkpoint', name: 'checkpoint', 'aria-describedby': 'checkpoint-help error-checkpoint' });
  const checkpointHelp = h('p', { class: 'help', id: 'checkpoint-help' });
  const sceneField = h('div', { class: 'field' }, h('label', { for: 'field-scene' }, 'Scene'), sceneSelect, fieldError('scene'));
  const checkpointField = h('div', { class: 'field' }, h('label', { for: 'field-checkpoint' }, 'Checkpoint'), checkpointSelect, checkpointHelp, fieldError('checkpoint'));

  // Goals.
  const goalBoxes = h('div', { class: 'goal-checks' });
  const otherGoals = h('input', { type: 'text', id: 'field-goals', name: 'goals', inputmode: 'numeric', autocomplete: 'off', placeholder: 'e.g. 3, 10, 26', 'aria-describedby': 'goals-help error-goals' });
  const goalsHelp = h('p', { class: 'help', id: 'goals-help' });
  const goalSet = h(
    'fieldset',
    { id: 'goals-set' },
    h('legend', {}, 'Goals'),
    goalBoxes,
    h('div', { class: 'field' }, h('label', { for: 'field-goals' }, 'Other goal states'), otherGoals, goalsHelp, fieldError('goals')),
  );

  // Settings.
  const inputs = new Map();
  const placeholderOf = new Map();
  const makeField = ([key, label, kinds, placeholder, help]) => {
    const input = h('input', {
      type: 'text',
      id: `field-${key}`,
      name: key,
      inputmode: 'decimal',
      autocomplete: 'off',
      'aria-describedby': `${help ? `help-${key} ` : ''}error-${key}`,
    });
    const labelEl = h('label', { for: `field-${key}` });
    const wrap = h('div', { class: 'field', dataset: { key } }, labelEl, input, help ? h('p', { class: 'help', id: `help-${key}` }, help) : null, fieldError(key));
    inputs.set(key, { input, labelEl, label, kinds, wrap });
    placeholderOf.set(input, placeholder);
    return wrap;
  };
  // Preset: the settings a job starts from; blank fields take its values.
  const presetSelect = h('select', { id: 'field-preset', name: 'preset', 'aria-describedby': 'preset-help error-preset' });
  const presetHelp = h('p', { class: 'help', id: 'preset-help' });
  const presetField = h('div', { class: 'field preset-field' }, h('label', { for: 'field-preset' }, 'Preset'), presetSelect, presetHelp, fieldError('preset'));
  const deviceSelect = h('select', { id: 'field-device', name: 'device', 'aria-describedby': 'error-device' },
    h('option', { value: '' }, 'Server default (auto)'), h('option', { value: 'cpu' }, 'CPU'), h('option', { value: 'cuda' }, 'CUDA GPU'), h('option', { value: 'auto' }, 'Auto'));
  const greedyBox = h('input', { type: 'checkbox', id: 'field-greedy', name: 'greedy' });
  const greedyField = h('div', { class: 'field check' }, h('label', {}, greedyBox, ' Greedy actions (the most probable, not sampled)'), fieldError('greedy'));
  const settings = h(
    'fieldset',
    {},
    h('legend', {}, 'Main settings'),
    presetField,
    h('p', { class: 'help' }, 'Blank fields take the preset’s values, shown in grey (a job from a checkpoint inherits its resolution and network sizes).'),
    h('div', { class: 'field-grid' }, FIELDS.map(makeField), h('div', { class: 'field' }, h('label', { for: 'field-device' }, 'Device'), deviceSelect, fieldError('device')), greedyField),
  );
  const extraConfig = h('textarea', { id: 'field-config', name: 'config', rows: 4, spellcheck: 'false', placeholder: '{"net": {"channels": [8, 16, 16], "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32}}', 'aria-describedby': 'config-help error-config' });
  const advanced = h(
    'details',
    { class: 'advanced' },
    h('summary', {}, 'More settings'),
    h('div', { class: 'field-grid' }, ADVANCED.map(makeField)),
    h('div', { class: 'field' }, h('label', { for: 'field-config' }, 'Other configuration (JSON object)'), extraConfig,
      h('p', { class: 'help', id: 'config-help' }, 'Any configuration keys (the CLI’s flags, with _ for -), merged over the fields above.'), fieldError('config')),
  );

  const summary = h('div', { class: 'form-summary', tabindex: '-1' });
  const submit = h('button', { type: 'submit', class: 'button primary' }, 'Queue job');
  const form = h(
    'form',
    { id: 'job-form', class: 'job-form', novalidate: true },
    kindSet,
    h('div', { class: 'panel' }, h('div', { class: 'field-grid two' }, sceneField, checkpointField)),
    h('div', { class: 'panel' }, goalSet),
    h('div', { class: 'panel' }, settings, advanced),
    summary,
    h('div', { class: 'form-actions' }, submit, h('a', { class: 'button', href: '#/jobs' }, 'Back to the jobs')),
  );

  clear(root).append(h('div', { class: 'page-head' }, h('h1', {}, 'Start work')), form);

  if (!scenes.size) {
    summary.append(errorBox({ detail: 'There are no scenes yet. Upload one on the Scenes page first.' }));
  }

  // Dynamic parts.
  let sceneGoals = [];
  function fillScenes() {
    const selected = sceneSelect.options.length ? sceneSelect.value : ctx.query.get('scene') || wantedCheckpoint?.scene || null;
    clear(sceneSelect);
    if (kind !== 'pretrain') sceneSelect.append(h('option', { value: '' }, '— the checkpoint’s scene —'));
    for (const scene of scenes.values()) {
      sceneSelect.append(h('option', { value: scene.id }, `${scene.name} (${scene.states} states)`));
    }
    const values = [...sceneSelect.options].map((o) => o.value);
    if (values.includes(selected)) sceneSelect.value = selected;
    else if ((kind === 'finetune' || kind === 'evaluate') && values.includes('')) sceneSelect.value = '';
    else sceneSelect.value = values.find((v) => v !== '') ?? '';
  }

  function fillCheckpoints() {
    const selected = checkpointSelect.value || wantedCheckpoint?.id || '';
    clear(checkpointSelect);
    const scene = sceneSelect.value;
    const options = checkpoints.filter((c) => suits(kind, c) && (!scene || c.scene === scene));
    if (kind === 'pretrain') {
      checkpointSelect.append(h('option', { value: '' }, 'None: pretraining starts from scratch'));
    } else if (kind === 'train' || kind === 'baseline') {
      checkpointSelect.append(h('option', { value: '' }, 'None: train from scratch'));
    } else {
      checkpointSelect.append(h('option', { value: '' }, options.length ? 'Choose a trained checkpoint…' : 'No trained checkpoint yet'));
    }
    for (const c of options) checkpointSelect.append(h('option', { value: c.id }, checkpointLabel(c)));
    if ([...checkpointSelect.options].some((o) => o.value === selected)) checkpointSelect.value = selected;
    checkpointSelect.disabled = kind === 'pretrain';
    checkpointHelp.textContent = {
      pretrain: 'Pretraining takes no checkpoint.',
      train: 'Optional: a pretrain checkpoint to start from.',
      baseline: 'Optional: a pretrain checkpoint to start from.',
      finetune: 'Required: the trained checkpoint to continue.',
      evaluate: 'Required: the trained checkpoint to evaluate.',
    }[kind];
    const resolution = inputs.get('resolution');
    if (resolution) resolution.input.disabled = Boolean(checkpointSelect.value);
  }

  async function fillGoals() {
    clear(goalBoxes);
    const scene = sceneSelect.value || byId.get(checkpointSelect.value)?.scene;
    sceneGoals = [];
    if (scene && scenes.has(scene)) {
      try {
        ({ goals: sceneGoals } = await getJSON(`/scenes/${scene}/goals`, { signal: ctx.signal }));
      } catch (error) {
        if (ctx.signal.aborted) return;
        goalBoxes.append(errorBox(error, 'Could not read the goals'));
      }
    }
    for (const goal of sceneGoals) {
      const id = `goal-${goal.state}`;
      goalBoxes.append(h('label', { class: 'chip', for: id }, h('input', { type: 'checkbox', id, value: String(goal.state), name: 'goal' }), ` state ${goal.state}`));
    }
    if (!sceneGoals.length) goalBoxes.append(h('p', { class: 'muted' }, scene ? 'This scene has no registered goals yet.' : 'Choose a scene to see its goals.'));
    goalsHelp.textContent =
      kind === 'evaluate'
        ? 'None chosen: the checkpoint’s training goals. Add other states to test unseen goals.'
        : 'None chosen: all of the scene’s registered goals. State numbers or goal ids, separated by commas.';
  }

  /** The preset a job would get: the one chosen, else the checkpoint's, else the server's. */
  function effectivePreset() {
    const checkpoint = byId.get(checkpointSelect.value);
    return presetSelect.value || checkpoint?.preset || presets.default;
  }

  function fillPresets() {
    const selected = presetSelect.value;
    clear(presetSelect);
    const checkpoint = byId.get(checkpointSelect.value);
    const fallback = checkpoint?.preset ? `the checkpoint’s (${checkpoint.preset})` : `this server’s default (${presets.default})`;
    const fallbackTime = checkpoint ? '' : ` · ${timeText(presetByName.get(presets.default)?.jobs[kind]?.expected_seconds, presets.measured)}`;
    presetSelect.append(h('option', { value: '' }, `Default: ${fallback}${kind === 'evaluate' ? '' : fallbackTime}`));
    for (const preset of presets.presets) {
      const time = kind === 'evaluate' ? '' : ` · ${timeText(preset.jobs[kind]?.expected_seconds, presets.measured)}`;
      presetSelect.append(h('option', { value: preset.name }, `${preset.name}${time}`));
    }
    presetSelect.value = [...presetSelect.options].some((o) => o.value === selected) ? selected : '';
    const preset = presetByName.get(effectivePreset());
    presetHelp.textContent = preset ? `${preset.name}: ${preset.summary}.` : '';
  }

  function showFields() {
    const config = presetByName.get(effectivePreset())?.jobs[kind]?.config || {};
    for (const { input, labelEl, label, kinds, wrap } of inputs.values()) {
      const shown = kinds.includes(kind);
      wrap.hidden = !shown;
      input.disabled = !shown || (input.name === 'resolution' && Boolean(checkpointSelect.value));
      labelEl.textContent = label(kind);
      const value = config[input.name];
      const fallback = placeholderOf.get(input);
      input.placeholder = value !== null && value !== undefined ? fmtNumber(value, 6) : typeof fallback === 'function' ? fallback(kind) : fallback || '';
    }
    greedyField.hidden = kind !== 'evaluate';
  }

  function clearErrors() {
    clear(summary);
    for (const [key, el] of fieldErrors) {
      el.hidden = true;
      el.textContent = '';
      const input = form.querySelector(`#field-${key}`);
      input?.removeAttribute('aria-invalid');
    }
  }

  /** The field an API detail is about, by the key or word it names. */
  function fieldFor(detail) {
    const key = /config key '([a-z_]+)/.exec(detail)?.[1];
    if (key) return inputs.get(key)?.wrap.hidden === false ? key : ['device', 'greedy', 'preset'].includes(key) ? key : 'config';
    if (/\bpreset\b/.test(detail)) return 'preset';
    if (/unknown config key|config must be/.test(detail)) return 'config';
    if (/\bgoals?\b/i.test(detail)) return 'goals';
    if (/checkpoint/i.test(detail)) return 'checkpoint';
    if (/scene/i.test(detail)) return 'scene';
    if (/kind/i.test(detail)) return 'kind';
    return null;
  }

  function showError(detail, key) {
    summary.append(errorBox({ detail }, 'The job was not queued'));
    if (!key) {
      summary.focus();
      return;
    }
    const el = fieldError(key);
    el.textContent = detail;
    el.hidden = false;
    const input = form.querySelector(`#field-${key}`) || form.querySelector(`[name="${key}"]`);
    if (input) {
      input.setAttribute('aria-invalid', 'true');
      const details = input.closest('details');
      if (details) details.open = true;
      input.focus();
    } else summary.focus();
  }

  function buildRequest() {
    const body = { kind };
    if (sceneSelect.value) body.scene = sceneSelect.value;
    if (checkpointSelect.value && !checkpointSelect.disabled) body.checkpoint = checkpointSelect.value;
    const goals = [...goalBoxes.querySelectorAll('input[type=checkbox]:checked')].map((box) => Number(box.value));
    for (const item of otherGoals.value.split(/[\s,;]+/).filter(Boolean)) {
      const number = Number(item);
      goals.push(Number.isInteger(number) && item.trim() !== '' ? number : item);
    }
    if (goals.length) body.goals = goals;
    const config = {};
    for (const [key, { input }] of inputs) {
      if (input.disabled) continue;
      const value = parseValue(input.value);
      if (value !== undefined) config[key] = value;
    }
    if (presetSelect.value) config.preset = presetSelect.value;
    if (deviceSelect.value) config.device = deviceSelect.value;
    if (kind === 'evaluate' && greedyBox.checked) config.greedy = true;
    if (extraConfig.value.trim()) {
      let extra;
      try {
        extra = JSON.parse(extraConfig.value);
      } catch (error) {
        throw Object.assign(new Error(`Other configuration is not valid JSON: ${error.message}`), { field: 'config' });
      }
      if (!extra || typeof extra !== 'object' || Array.isArray(extra)) {
        throw Object.assign(new Error('Other configuration must be a JSON object, like {"gamma": 0.99}.'), { field: 'config' });
      }
      Object.assign(config, extra);
    }
    if (Object.keys(config).length) body.config = config;
    return body;
  }

  form.addEventListener('change', (event) => {
    if (event.target.name === 'kind') {
      kind = event.target.value;
      fillScenes();
      fillCheckpoints();
      fillPresets();
      showFields();
      fillGoals();
    } else if (event.target === sceneSelect) {
      fillCheckpoints();
      fillPresets();
      showFields();
      fillGoals();
    } else if (event.target === checkpointSelect) {
      fillPresets();
      showFields();
      if (!sceneSelect.value) fillGoals();
    } else if (event.target === presetSelect) {
      fillPresets();
      showFields();
    }
  });

  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    clearErrors();
    let body;
    try {
      body = buildRequest();
    } catch (error) {
      showError(error.message, error.field);
      return;
    }
    submit.disabled = true;
    submit.textContent = 'Queueing…';
    try {
      const job = await postJSON('/jobs', body, { signal: ctx.signal });
      location.hash = `#/jobs/${job.id}`;
    } catch (error) {
      if (ctx.signal.aborted) return;
      const detail = error.detail || error.message;
      showError(detail, fieldFor(detail));
    } finally {
      submit.disabled = false;
      submit.textContent = 'Queue job';
    }
  });

  fillScenes();
  fillCheckpoints();
  fillPresets();
  showFields();
  await fillGoals();
}
