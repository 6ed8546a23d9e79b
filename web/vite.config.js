// Vite build of the dashboard: web/index.html + web/src -> web/dist (served by the gateway).
// `npm run dev` proxies /api (REST and the WebSocket) to a running gateway, FEEDER_API (default: the
// one `make demo` starts, http://127.0.0.1:8080), so the dashboard is developed against the real API.
import { defineConfig } from 'vite';

const api = process.env.FEEDER_API || 'http://127.0.0.1:8080';

export default defineConfig({
  base: './', // relative asset URLs: the files work wherever the gateway mounts them
  build: {
    outDir: 'dist',
    emptyOutDir: true,
    target: 'es2022',
    assetsInlineLimit: 0,
    sourcemap: false,
  },
  server: {
    host: '127.0.0.1',
    proxy: { '/api': { target: api, changeOrigin: true, ws: true } },
  },
  preview: { host: '127.0.0.1' },
});
