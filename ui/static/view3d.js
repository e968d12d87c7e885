// The 3D view of a session: the Panda from its URDF and meshes (served by `assist ui` from
// pybullet_data), the table, the objects labelled as the page's buttons are, the obstacles.
// Frames follow docs/protocol.md: the robot's base frame, x forward, y left, z up, metres.
import * as THREE from "three";
import { OBJLoader } from "three/examples/jsm/loaders/OBJLoader.js";
import URDFLoader from "/vendor/urdf-loader/URDFLoader.js";

const TABLE = { center: [0.45, 0.0, -0.02], half_extents: [0.65, 0.8, 0.02], color: [0.8, 0.7, 0.55, 1] };
const ARM_JOINTS = ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4",
  "panda_joint5", "panda_joint6", "panda_joint7"];
const FINGERS = ["panda_finger_joint1", "panda_finger_joint2"];
// at most ?fps= frames a second (30; 0 draws nothing after the first), and only when
// something moved
const FPS = Number(new URLSearchParams(location.search).get("fps") ?? 30);
const SOFTWARE_GL = /swiftshader|llvmpipe|software/i;
const STILL = 1e-4; // rad (and m of aperture): a change smaller than this is not drawn

// whether this browser's WebGL draws on the CPU (SwiftShader, llvmpipe): no GPU to use
function drawsInSoftware() {
  const gl = document.createElement("canvas").getContext("webgl2");
  const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
  return Boolean(info) && SOFTWARE_GL.test(gl.getParameter(info.UNMASKED_RENDERER_WEBGL));
}

function boxMesh(box, opacity = 1) {
  const [hx, hy, hz] = box.half_extents;
  const [r, g, b] = box.color || [0.6, 0.6, 0.6];
  const material = new THREE.MeshStandardMaterial({
    color: new THREE.Color(r, g, b), roughness: 0.8, transparent: opacity < 1, opacity,
  });
  const mesh = new THREE.Mesh(new THREE.BoxGeometry(2 * hx, 2 * hy, 2 * hz), material);
  mesh.position.set(...box.center);
  mesh.rotation.z = box.yaw || 0;
  return mesh;
}

function label(text, color) {
  const canvas = document.createElement("canvas");
  canvas.width = 128;
  canvas.height = 64;
  const g = canvas.getContext("2d");
  g.fillStyle = "rgba(255,255,255,0.85)";
  g.fillRect(0, 0, 128, 64);
  g.strokeStyle = color;
  g.lineWidth = 8;
  g.strokeRect(0, 0, 128, 64);
  g.fillStyle = "#111";
  g.font = "bold 40px sans-serif";
  g.textAlign = "center";
  g.textBaseline = "middle";
  g.fillText(text, 64, 34);
  const sprite = new THREE.Sprite(new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(canvas) }));
  sprite.scale.set(0.08, 0.04, 1);
  return sprite;
}

export function objectLabel(index) {
  return String(index + 1); // the page's buttons carry the same numbers
}

export function cssColor(rgba) {
  const [r, g, b] = rgba.map((v) => Math.round(255 * v));
  return `rgb(${r},${g},${b})`;
}

export class View3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.software = drawsInSoftware();
    // in software, smoothing the edges (multisampling) costs more than the whole scene
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: !this.software });
    // in software, every pixel is the CPU's: draw at half the resolution, scaled up
    this.renderer.setPixelRatio(this.software ? 0.5 : window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xeef1f5);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.05, 20);
    this.camera.up.set(0, 0, 1);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.1));
    const sun = new THREE.DirectionalLight(0xffffff, 0.8);
    sun.position.set(1.5, 1.0, 2.5);
    this.scene.add(sun);
    this.scene.add(boxMesh(TABLE));
    this.sceneGroup = new THREE.Group();
    this.scene.add(this.sceneGroup);
    this.robot = null;
    this.shown = null; // the joints and aperture drawn last
    this.pending = null; // joints that came before the robot's meshes
    this.meshes = this._meshDetail();
    this.ready = this._loadRobot();
    this.dirty = true;
    this.frames = 0;
    this.lastFrame = 0;
    new ResizeObserver(() => this._resize()).observe(canvas);
    this._resize();
    this.renderer.setAnimationLoop((now) => this._frame(now));
  }

  // The URDF's visual meshes (100 k triangles) where the browser draws with a GPU; its
  // collision meshes (3 k) where it draws in software, which the visual ones would stall
  // for a quarter of a second a frame, input and all. ?meshes=visual|collision chooses.
  _meshDetail() {
    const asked = new URLSearchParams(location.search).get("meshes");
    if (asked === "visual" || asked === "collision") return asked;
    return this.software ? "collision" : "visual";
  }

  _frame(now) {
    if (!this.dirty || now - this.lastFrame < 1000 / FPS || (FPS <= 0 && this.frames > 0)) return;
    this.dirty = false;
    this.lastFrame = now;
    this.frames += 1;
    this.renderer.render(this.scene, this.camera);
  }

  _loadRobot() {
    const loader = new URDFLoader();
    loader.packages = "/robot";
    const objects = new OBJLoader();
    const material = new THREE.MeshLambertMaterial({ color: 0xd9dde3 });
    loader.loadMeshCb = (path, manager, _, done) => {
      objects.load(path.replace("/meshes/visual/", `/meshes/${this.meshes}/`), (group) => {
        group.traverse((child) => {
          if (child.isPoints || child.isLine) child.visible = false; // the files' stray points and edges
          if (!child.isMesh) return;
          if (!child.geometry.attributes.normal) child.geometry.computeVertexNormals();
          child.material = material;
        });
        done(group);
      }, undefined, (error) => done(null, error));
    };
    return new Promise((resolve, reject) => {
      loader.load("/robot/panda.urdf", (robot) => {
        this.robot = robot;
        this.scene.add(robot);
        this.dirty = true;
        if (this.pending) this.setJoints(...this.pending);
        resolve(robot);
      }, undefined, reject);
    });
  }

  _resize() {
    const width = this.canvas.clientWidth || 640;
    const height = this.canvas.clientHeight || 480;
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  setCamera(pose) {
    this.camera.fov = pose.fov;
    this.camera.position.set(...pose.position);
    this.camera.lookAt(new THREE.Vector3(...pose.target));
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  setScene(scene) {
    this.sceneGroup.clear();
    scene.objects.forEach((object, index) => {
      const mesh = boxMesh(object.box);
      this.sceneGroup.add(mesh);
      const tag = label(objectLabel(index), cssColor(object.box.color));
      tag.position.set(object.box.center[0], object.box.center[1],
        object.box.center[2] + object.box.half_extents[2] + 0.045);
      this.sceneGroup.add(tag);
    });
    for (const box of scene.obstacles || []) this.sceneGroup.add(boxMesh(box, 0.55));
    for (const box of scene.unreachable || []) this.sceneGroup.add(boxMesh(box, 0.8));
    this.dirty = true;
  }

  setJoints(joints, aperture) {
    if (!this.robot) {
      this.pending = [joints, aperture];
      return;
    }
    // a still arm (its state comes 60 times a second all the same, give or take the
    // physics' last digits) draws no frame
    const shown = [...joints.slice(0, ARM_JOINTS.length), aperture ?? 0.08];
    if (this.shown && shown.every((v, i) => Math.abs(v - this.shown[i]) < STILL)) return;
    this.shown = shown;
    ARM_JOINTS.forEach((name, i) => this.robot.setJointValue(name, joints[i]));
    for (const name of FINGERS) this.robot.setJointValue(name, shown[ARM_JOINTS.length] / 2);
    this.dirty = true;
  }

  // what the view shows is drawn again (after a change the view cannot see, e.g. visibility)
  redraw() {
    this.dirty = true;
  }
}
