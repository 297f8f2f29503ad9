#version 330 core
uniform vec2 screen;
uniform vec4 box;  // x, y, w, h in pixels, origin top left
in vec2 corner;
out vec2 uv;
void main() {
    vec2 p = box.xy + corner * box.zw;
    gl_Position = vec4(p.x / screen.x * 2.0 - 1.0, 1.0 - p.y / screen.y * 2.0, 0.0, 1.0);
    uv = corner;
}
