// hausr's web page: hash routes, one page module each. Every page gets a context whose signal
// aborts when the route changes, so its streams, timers and observers stop with it.

import { h, clear, errorBox } from './js/dom.js';
import * as jobs from './js/pages/jobs.js';
import * as job from './js/pages/job.js';
import * as scenes from './js/pages/scenes.js';
import * as scene from './js/pages/scene.js';
import * as newJob from './js/pages/new.js';

const routes = [
  { pattern: /^\/jobs\/?$/, page: jobs, nav: 'jobs' },
  { pattern: /^\/jobs\/([^/]+)\/?$/, page: job, nav: 'jobs' },
  { pattern: /^\/scenes\/?$/, page: scenes, nav: 'scenes' },
  { pattern: /^\/scenes\/([^/]+)\/?$/, page: scene, nav: 'scenes' },
  { pattern: /^\/new\/?$/, page: newJob, nav: 'new' },
];

const main = document.getElementById('main');
let current = null;

function parseHash() {
  const raw = decodeURIComponent(location.hash.replace(/^#/, '')) || '/jobs';
  const [path, query = ''] = raw.split('?');
  return { path: path.startsWith('/') ? path : `/${path}`, query: new URLSearchParams(query) };
}

async function route() {
  const { path, query } = parseHash();
  if (current) current.controller.abort();
  const controller = new AbortController();
  current = { controller };
  const match = routes.map((r) => ({ r, m: r.pattern.exec(path) })).find(({ m }) => m);
  for (const a of document.querySelectorAll('nav.main-nav a')) {
    if (match && a.dataset.nav === match.r.nav) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  clear(main);
  main.removeAttribute('aria-busy');
  if (!match) {
    document.title = 'Not found · hausr';
    main.append(
      h('h1', {}, 'Nothing here'),
      h('p', {}, 'This page does not exist. ', h('a', { href: '#/jobs' }, 'See the jobs'), '.'),
    );
    return;
  }
  const ctx = {
    signal: controller.signal,
    params: match.m.slice(1).map(decodeURIComponent),
    query,
    setTitle(title) {
      document.title = `${title} · hausr`;
    },
  };
  main.setAttribute('aria-busy', 'true');
  try {
    await match.r.page.render(main, ctx);
  } catch (error) {
    if (controller.signal.aborted || error.name === 'AbortError') return;
    clear(main);
    main.append(h('h1', {}, 'Something went wrong'), errorBox(error));
  } finally {
    if (!controller.signal.aborted) main.removeAttribute('aria-busy');
  }
}

window.addEventListener('hashchange', () => {
  route();
  // Move focus to the new page for keyboard and screen-reader users.
  main.focus({ preventScroll: true });
  window.scrollTo(0, 0);
});

if (!location.hash) history.replaceState(null, '', '#/jobs');
route();
