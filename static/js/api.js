// Talking to the hausr API: JSON requests, problem+json errors, the bearer token (asked for
// once on a 401 and kept in localStorage), images behind the token, and Server-Sent Events
// read through fetch (EventSource cannot send an Authorization header).

const TOKEN_KEY = 'hausr.token';

/** A refused or failed request; `detail` is the API's problem detail. */
export class ApiError extends Error {
  constructor(status, problem) {
    const detail = (problem && (problem.detail || problem.title)) || `HTTP ${status}`;
    super(detail);
    this.name = 'ApiError';
    this.status = status;
    this.problem = problem || null;
    this.detail = detail;
  }
}

export function storedToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || null;
  } catch {
    return null;
  }
}

function storeToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    // Private mode without storage: the token lives for this page only.
  }
  memoryToken = token || null;
}

let memoryToken = null;
function currentToken() {
  return storedToken() || memoryToken;
}

export function forgetToken() {
  storeToken(null);
}

// One prompt at a time, however many requests were refused together.
let pendingPrompt = null;

function askForToken(message) {
  if (pendingPrompt) return pendingPrompt;
  const dialog = document.getElementById('token-dialog');
  const form = dialog.querySelector('form');
  const input = dialog.querySelector('input[name="token"]');
  const error = dialog.querySelector('.token-error');
  error.textContent = message || '';
  error.hidden = !message;
  input.value = '';
  pendingPrompt = new Promise((resolve) => {
    const submit = (event) => {
      event.preventDefault();
      const token = input.value.trim();
      if (!token) {
        error.textContent = 'Enter the token the server was started with.';
        error.hidden = false;
        input.focus();
        return;
      }
      form.removeEventListener('submit', submit);
      dialog.removeEventListener('cancel', keepOpen);
      storeToken(token);
      dialog.close();
      pendingPrompt = null;
      resolve(token);
    };
    // Without a token nothing works, so Escape does not dismiss the dialog.
    const keepOpen = (event) => event.preventDefault();
    form.addEventListener('submit', submit);
    dialog.addEventListener('cancel', keepOpen);
  });
  if (!dialog.open) dialog.showModal();
  input.focus();
  return pendingPrompt;
}

async function readProblem(response) {
  const text = await response.text().catch(() => '');
  if (!text) return { status: response.status, title: response.statusText };
  try {
    return JSON.parse(text);
  } catch {
    return { status: response.status, detail: text.slice(0, 500) };
  }
}

/**
 * fetch() with the token; a 401 asks for the token and tries again. Resolves to the Response
 * when it is 2xx, throws an ApiError otherwise.
 */
export async function request(path, options = {}) {
  for (let attempt = 0; ; attempt += 1) {
    const headers = { Accept: 'application/json', ...(options.headers || {}) };
    const token = currentToken();
    if (token) headers.Authorization = `Bearer ${token}`;
    let body = options.body;
    if (options.json !== undefined) {
      headers['Content-Type'] = 'application/json';
      body = JSON.stringify(options.json);
    }
    const response = await fetch(path, {
      method: options.method || 'GET',
      headers,
      body,
      signal: options.signal,
      cache: options.cache,
    });
    if (response.status === 401 && attempt < 5) {
      const problem = await readProblem(response);
      const message = token ? `That token was refused: ${problem.detail || 'unauthorized'}.` : '';
      if (token) forgetToken();
      await askForToken(message);
      continue;
    }
    if (!response.ok) throw new ApiError(response.status, await readProblem(response));
    return response;
  }
}

/** The JSON body of a 2xx answer (null for 204). */
export async function getJSON(path, options) {
  const response = await request(path, options);
  if (response.status === 204) return null;
  return response.json();
}

export function postJSON(path, json, options = {}) {
  return getJSON(path, { ...options, method: 'POST', json });
}

/** POSTs a file as the named part of a multipart body. */
export function postFile(path, field, file, options = {}) {
  const form = new FormData();
  form.append(field, file, file.name || field);
  return getJSON(path, { ...options, method: 'POST', body: form });
}

/** A state's view URL. */
export function viewPath(scene, state) {
  return `/scenes/${encodeURIComponent(scene)}/states/${state}/view`;
}

/**
 * Shows `path` (an image the API serves) in `img`. With a token the image is fetched with it
 * and shown from a blob URL; without one the browser loads it directly (and caches it).
 */
export async function loadImage(img, path, signal) {
  const token = currentToken();
  if (!token) {
    img.src = path;
    return;
  }
  try {
    const response = await request(path, { headers: { Accept: 'image/png,image/*' }, signal });
    const blob = await response.blob();
    const url = URL.createObjectURL(blob);
    img.addEventListener('load', () => URL.revokeObjectURL(url), { once: true });
    img.addEventListener('error', () => URL.revokeObjectURL(url), { once: true });
    img.src = url;
  } catch (error) {
    if (error.name === 'AbortError') return;
    img.alt = `${img.alt} (not available: ${error.message})`;
    img.classList.add('broken');
  }
}

/**
 * Images that load when they come near the viewport. `observe(img, path)` registers one;
 * `disconnect()` stops (a page's cleanup).
 */
export function lazyImages(signal) {
  const paths = new WeakMap();
  const observer = new IntersectionObserver(
    (entries) => {
      for (const entry of entries) {
        if (!entry.isIntersecting) continue;
        observer.unobserve(entry.target);
        loadImage(entry.target, paths.get(entry.target), signal);
      }
    },
    { rootMargin: '400px 0px' },
  );
  signal.addEventListener('abort', () => observer.disconnect());
  return {
    observe(img, path) {
      paths.set(img, path);
      observer.observe(img);
    },
  };
}

function sleep(ms, signal) {
  return new Promise((resolve) => {
    const timer = setTimeout(resolve, ms);
    signal?.addEventListener('abort', () => {
      clearTimeout(timer);
      resolve();
    });
  });
}

/**
 * Follows a Server-Sent Events stream: `onEvent(name, data)` for each event (data parsed as
 * JSON), `onEnd()` once the server ends the stream (the job is over, or the server stops).
 * Network failures are retried with back-off until `signal` aborts; a 404 ends it.
 */
export function followEvents(path, { signal, onEvent, onEnd, onError }) {
  const run = async () => {
    let delay = 1000;
    while (!signal.aborted) {
      try {
        const response = await request(path, {
          headers: { Accept: 'text/event-stream' },
          signal,
          cache: 'no-store',
        });
        delay = 1000;
        const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
        let buffer = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buffer += value.replace(/\r\n?/g, '\n');
          let end;
          while ((end = buffer.indexOf('\n\n')) >= 0) {
            const block = buffer.slice(0, end);
            buffer = buffer.slice(end + 2);
            dispatch(block, onEvent);
          }
        }
        if (!signal.aborted) onEnd?.();
        return;
      } catch (error) {
        if (signal.aborted || error.name === 'AbortError') return;
        if (error instanceof ApiError && error.status >= 400 && error.status < 500) {
          onError?.(error);
          return;
        }
        await sleep(delay, signal);
        delay = Math.min(delay * 2, 15000);
      }
    }
  };
  run();
}

function dispatch(block, onEvent) {
  let name = 'message';
  const data = [];
  for (const line of block.split('\n')) {
    if (!line || line.startsWith(':')) continue;
    const colon = line.indexOf(':');
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? '' : line.slice(colon + 1);
    if (value.startsWith(' ')) value = value.slice(1);
    if (field === 'event') name = value;
    else if (field === 'data') data.push(value);
  }
  if (!data.length) return;
  let parsed;
  try {
    parsed = JSON.parse(data.join('\n'));
  } catch {
    return;
  }
  onEvent(name, parsed);
}
